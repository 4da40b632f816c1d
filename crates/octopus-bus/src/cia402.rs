//! The CiA 402 drive state machine (IEC 61800-7-201 "drive profile"), shared
//! by all backends: status and control word encodings, the device-side state
//! machine simulated and emulated drives run, and the controller-side steps
//! that enable and disable a drive.

/// The status word (object 0x6041).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct StatusWord(pub u16);

/// The control word (object 0x6040).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct ControlWord(pub u16);

/// The states of the CiA 402 power state machine.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Cia402State {
    /// Initialising; no command accepted.
    NotReadyToSwitchOn,
    /// Power stage off, waiting for "shutdown".
    SwitchOnDisabled,
    /// Ready; power stage may be switched on.
    ReadyToSwitchOn,
    /// Power stage on, motor not driven.
    SwitchedOn,
    /// Motor driven, following targets.
    OperationEnabled,
    /// Stopping (or stopped and holding) after a quick stop.
    QuickStopActive,
    /// Reacting to a fault (braking) before entering `Fault`.
    FaultReactionActive,
    /// Faulted; power stage off until a fault reset.
    Fault,
}

impl Cia402State {
    /// Whether the power stage drives the motor in this state.
    pub fn power_stage_on(self) -> bool {
        matches!(
            self,
            Cia402State::OperationEnabled
                | Cia402State::QuickStopActive
                | Cia402State::FaultReactionActive
        )
    }

    /// Human name, as the standard spells it.
    pub fn name(self) -> &'static str {
        match self {
            Cia402State::NotReadyToSwitchOn => "not ready to switch on",
            Cia402State::SwitchOnDisabled => "switch on disabled",
            Cia402State::ReadyToSwitchOn => "ready to switch on",
            Cia402State::SwitchedOn => "switched on",
            Cia402State::OperationEnabled => "operation enabled",
            Cia402State::QuickStopActive => "quick stop active",
            Cia402State::FaultReactionActive => "fault reaction active",
            Cia402State::Fault => "fault",
        }
    }
}

impl std::fmt::Display for Cia402State {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl StatusWord {
    /// Bit 7: warning.
    pub const WARNING: u16 = 1 << 7;
    /// Bit 9: remote (the drive obeys the bus).
    pub const REMOTE: u16 = 1 << 9;
    /// Bit 10: target reached.
    pub const TARGET_REACHED: u16 = 1 << 10;
    /// Bit 11: internal limit active.
    pub const INTERNAL_LIMIT: u16 = 1 << 11;
    /// Bit 12 in CSP: the drive follows the target.
    pub const FOLLOWS_TARGET: u16 = 1 << 12;
    /// Bit 13 in CSP: following error.
    pub const FOLLOWING_ERROR: u16 = 1 << 13;

    /// The state encoded in bits 0–3, 5 and 6.
    pub fn state(self) -> Cia402State {
        let w = self.0;
        if w & 0x4F == 0x00 {
            Cia402State::NotReadyToSwitchOn
        } else if w & 0x4F == 0x40 {
            Cia402State::SwitchOnDisabled
        } else if w & 0x6F == 0x21 {
            Cia402State::ReadyToSwitchOn
        } else if w & 0x6F == 0x23 {
            Cia402State::SwitchedOn
        } else if w & 0x6F == 0x27 {
            Cia402State::OperationEnabled
        } else if w & 0x6F == 0x07 {
            Cia402State::QuickStopActive
        } else if w & 0x4F == 0x0F {
            Cia402State::FaultReactionActive
        } else if w & 0x4F == 0x08 {
            Cia402State::Fault
        } else {
            // Bit patterns the standard leaves undefined read as not ready.
            Cia402State::NotReadyToSwitchOn
        }
    }

    /// The state bits for `state` (voltage-enabled bit 4 set whenever the
    /// power stage may be on), without the flag bits.
    pub fn encode(state: Cia402State) -> u16 {
        match state {
            Cia402State::NotReadyToSwitchOn => 0x0000,
            Cia402State::SwitchOnDisabled => 0x0040,
            Cia402State::ReadyToSwitchOn => 0x0031,
            Cia402State::SwitchedOn => 0x0033,
            Cia402State::OperationEnabled => 0x0037,
            Cia402State::QuickStopActive => 0x0017,
            Cia402State::FaultReactionActive => 0x001F,
            Cia402State::Fault => 0x0018,
        }
    }

    /// Whether flag bit(s) `mask` are set.
    pub fn has(self, mask: u16) -> bool {
        self.0 & mask == mask
    }
}

/// A device command decoded from the control word.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    /// Bit 1 clear: power stage off.
    DisableVoltage,
    /// Bit 1 set, bit 2 clear.
    QuickStop,
    /// 0b110 in bits 0–2.
    Shutdown,
    /// 0b0111 in bits 0–3 (also "disable operation").
    SwitchOn,
    /// 0b1111 in bits 0–3.
    EnableOperation,
}

impl ControlWord {
    /// Shutdown: → ready to switch on.
    pub const SHUTDOWN: ControlWord = ControlWord(0x0006);
    /// Switch on (and disable operation): → switched on.
    pub const SWITCH_ON: ControlWord = ControlWord(0x0007);
    /// Enable operation: → operation enabled.
    pub const ENABLE_OPERATION: ControlWord = ControlWord(0x000F);
    /// Disable voltage: → switch on disabled.
    pub const DISABLE_VOLTAGE: ControlWord = ControlWord(0x0000);
    /// Quick stop: → quick stop active.
    pub const QUICK_STOP: ControlWord = ControlWord(0x0002);
    /// Fault reset (acts on the rising edge of bit 7).
    pub const FAULT_RESET: ControlWord = ControlWord(0x0080);

    /// Bit 7, fault reset.
    pub fn fault_reset(self) -> bool {
        self.0 & 0x80 != 0
    }

    /// The command in bits 0–3.
    pub fn command(self) -> Command {
        let w = self.0;
        if w & 0x02 == 0 {
            Command::DisableVoltage
        } else if w & 0x06 == 0x02 {
            Command::QuickStop
        } else if w & 0x07 == 0x06 {
            Command::Shutdown
        } else if w & 0x0F == 0x07 {
            Command::SwitchOn
        } else {
            Command::EnableOperation
        }
    }
}

/// The device side of the state machine: what a drive does with the control
/// words it receives. Simulated and emulated drives both run this.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cia402Device {
    state: Cia402State,
    last_control: ControlWord,
}

impl Default for Cia402Device {
    fn default() -> Self {
        Self::new()
    }
}

impl Cia402Device {
    /// A drive just powered up.
    pub fn new() -> Self {
        Cia402Device {
            state: Cia402State::NotReadyToSwitchOn,
            last_control: ControlWord::DISABLE_VOLTAGE,
        }
    }

    /// The current state.
    pub fn state(&self) -> Cia402State {
        self.state
    }

    /// Status word bits for the current state (the application ORs in flags).
    pub fn status_bits(&self) -> u16 {
        StatusWord::encode(self.state) | StatusWord::REMOTE
    }

    /// A fault occurred (following error, over-current, injected): start the
    /// fault reaction. Does nothing if already faulted.
    pub fn raise_fault(&mut self) {
        if !matches!(
            self.state,
            Cia402State::Fault | Cia402State::FaultReactionActive
        ) {
            self.state = Cia402State::FaultReactionActive;
        }
    }

    /// The application finished its fault reaction (motor stopped): → fault.
    pub fn fault_reaction_done(&mut self) {
        if self.state == Cia402State::FaultReactionActive {
            self.state = Cia402State::Fault;
        }
    }

    /// One cycle with control word `cw`; `fault_present` says whether the
    /// fault's cause is still there (a reset is refused while it is).
    pub fn step(&mut self, cw: ControlWord, fault_present: bool) -> Cia402State {
        use Cia402State as S;
        use Command as C;
        let reset_edge = cw.fault_reset() && !self.last_control.fault_reset();
        self.last_control = cw;
        let cmd = cw.command();
        self.state = match (self.state, cmd) {
            (S::NotReadyToSwitchOn, _) => S::SwitchOnDisabled, // T1, self-test done
            (S::Fault, _) if reset_edge && !fault_present => S::SwitchOnDisabled, // T15
            (S::Fault, _) => S::Fault,
            (S::FaultReactionActive, _) => S::FaultReactionActive,
            (S::SwitchOnDisabled, C::Shutdown) => S::ReadyToSwitchOn, // T2
            (S::SwitchOnDisabled, _) => S::SwitchOnDisabled,
            (S::ReadyToSwitchOn, C::SwitchOn | C::EnableOperation) => S::SwitchedOn, // T3
            (S::ReadyToSwitchOn, C::DisableVoltage | C::QuickStop) => S::SwitchOnDisabled, // T7
            (S::ReadyToSwitchOn, C::Shutdown) => S::ReadyToSwitchOn,
            (S::SwitchedOn, C::EnableOperation) => S::OperationEnabled, // T4
            (S::SwitchedOn, C::Shutdown) => S::ReadyToSwitchOn,         // T6
            (S::SwitchedOn, C::DisableVoltage | C::QuickStop) => S::SwitchOnDisabled, // T10
            (S::SwitchedOn, C::SwitchOn) => S::SwitchedOn,
            (S::OperationEnabled, C::SwitchOn) => S::SwitchedOn, // T5
            (S::OperationEnabled, C::Shutdown) => S::ReadyToSwitchOn, // T8
            (S::OperationEnabled, C::DisableVoltage) => S::SwitchOnDisabled, // T9
            (S::OperationEnabled, C::QuickStop) => S::QuickStopActive, // T11
            (S::OperationEnabled, C::EnableOperation) => S::OperationEnabled,
            (S::QuickStopActive, C::DisableVoltage) => S::SwitchOnDisabled, // T12
            (S::QuickStopActive, C::EnableOperation) => S::OperationEnabled, // T16
            (S::QuickStopActive, _) => S::QuickStopActive, // holds (quick-stop option 6)
        };
        self.state
    }
}

/// Controller side: picks the control word that moves a drive one step
/// towards operation enabled, and produces the rising edge a fault reset needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Enabler {
    last: ControlWord,
}

/// What [`Enabler::step`] decided.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EnableStep {
    /// The control word to send this cycle.
    pub control_word: ControlWord,
    /// The drive is in operation enabled.
    pub enabled: bool,
}

impl Enabler {
    /// A fresh sequencer.
    pub fn new() -> Self {
        Self::default()
    }

    /// The next control word for a drive reporting `status`.
    pub fn step(&mut self, status: StatusWord) -> EnableStep {
        use Cia402State as S;
        let state = status.state();
        let cw = match state {
            S::NotReadyToSwitchOn | S::FaultReactionActive => ControlWord::DISABLE_VOLTAGE,
            // Alternate so that bit 7 rises: 0x00 then 0x80.
            S::Fault if self.last.fault_reset() => ControlWord::DISABLE_VOLTAGE,
            S::Fault => ControlWord::FAULT_RESET,
            S::SwitchOnDisabled => ControlWord::SHUTDOWN,
            S::ReadyToSwitchOn => ControlWord::SWITCH_ON,
            S::SwitchedOn | S::OperationEnabled | S::QuickStopActive => {
                ControlWord::ENABLE_OPERATION
            }
        };
        self.last = cw;
        EnableStep {
            control_word: cw,
            enabled: state == S::OperationEnabled,
        }
    }
}

/// The control word that takes a drive down to a safe, unpowered state
/// (switch on disabled) in one step from any state.
pub fn disable() -> ControlWord {
    ControlWord::DISABLE_VOLTAGE
}

#[cfg(test)]
mod tests {
    use super::*;
    use Cia402State as S;

    #[test]
    fn status_words_decode_per_the_standard_table() {
        // Typical words seen on real drives (with remote, target reached and
        // voltage-enabled bits in various combinations).
        for (w, s) in [
            (0x0000, S::NotReadyToSwitchOn),
            (0x0250, S::SwitchOnDisabled),
            (0x0231, S::ReadyToSwitchOn),
            (0x0233, S::SwitchedOn),
            (0x1637, S::OperationEnabled),
            (0x0217, S::QuickStopActive),
            (0x021F, S::FaultReactionActive),
            (0x0218, S::Fault),
            (0x0208, S::Fault),
        ] {
            assert_eq!(StatusWord(w).state(), s, "{w:#06x}");
        }
        for s in [
            S::NotReadyToSwitchOn,
            S::SwitchOnDisabled,
            S::ReadyToSwitchOn,
            S::SwitchedOn,
            S::OperationEnabled,
            S::QuickStopActive,
            S::FaultReactionActive,
            S::Fault,
        ] {
            assert_eq!(StatusWord(StatusWord::encode(s)).state(), s);
        }
    }

    #[test]
    fn control_words_decode() {
        assert_eq!(ControlWord(0x06).command(), Command::Shutdown);
        assert_eq!(ControlWord(0x07).command(), Command::SwitchOn);
        assert_eq!(ControlWord(0x0F).command(), Command::EnableOperation);
        assert_eq!(ControlWord(0x00).command(), Command::DisableVoltage);
        assert_eq!(ControlWord(0x0D).command(), Command::DisableVoltage);
        assert_eq!(ControlWord(0x02).command(), Command::QuickStop);
        assert_eq!(ControlWord(0x0B).command(), Command::QuickStop);
    }

    #[test]
    fn enabler_brings_a_fresh_drive_to_operation_enabled_in_five_cycles() {
        let mut dev = Cia402Device::new();
        let mut en = Enabler::new();
        let mut cycles = 0;
        loop {
            let step = en.step(StatusWord(dev.status_bits()));
            if step.enabled {
                break;
            }
            dev.step(step.control_word, false);
            cycles += 1;
            assert!(cycles < 10, "stuck in {}", dev.state());
        }
        // not-ready -> disabled -> ready -> switched on -> enabled.
        assert_eq!(cycles, 4);
        assert!(dev.state().power_stage_on());
    }

    #[test]
    fn fault_needs_a_reset_edge_and_the_cause_gone() {
        let mut dev = Cia402Device::new();
        for cw in [
            ControlWord::SHUTDOWN,
            ControlWord::SHUTDOWN,
            ControlWord::SWITCH_ON,
            ControlWord::ENABLE_OPERATION,
        ] {
            dev.step(cw, false);
        }
        assert_eq!(dev.state(), S::OperationEnabled);
        dev.raise_fault();
        assert_eq!(dev.state(), S::FaultReactionActive);
        dev.fault_reaction_done();
        assert_eq!(dev.state(), S::Fault);
        assert!(!dev.state().power_stage_on());
        // Reset while the cause is present: refused.
        dev.step(ControlWord::FAULT_RESET, true);
        assert_eq!(dev.state(), S::Fault);
        // Holding bit 7 high is no edge.
        dev.step(ControlWord::FAULT_RESET, false);
        assert_eq!(dev.state(), S::Fault);
        // The enabler produces the edge and re-enables.
        let mut en = Enabler::new();
        for _ in 0..10 {
            let s = en.step(StatusWord(dev.status_bits()));
            if s.enabled {
                break;
            }
            dev.step(s.control_word, false);
        }
        assert_eq!(dev.state(), S::OperationEnabled);
    }

    #[test]
    fn quick_stop_holds_until_disabled_or_re_enabled() {
        let mut dev = Cia402Device::new();
        for cw in [
            ControlWord::SHUTDOWN,
            ControlWord::SHUTDOWN,
            ControlWord::SWITCH_ON,
            ControlWord::ENABLE_OPERATION,
        ] {
            dev.step(cw, false);
        }
        dev.step(ControlWord::QUICK_STOP, false);
        assert_eq!(dev.state(), S::QuickStopActive);
        assert!(
            dev.state().power_stage_on(),
            "holds the load while quick-stopped"
        );
        dev.step(ControlWord::QUICK_STOP, false);
        assert_eq!(dev.state(), S::QuickStopActive);
        dev.step(disable(), false);
        assert_eq!(dev.state(), S::SwitchOnDisabled);
    }
}
