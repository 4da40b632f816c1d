//! Backend configuration (TOML `[ethercat]` table): drive map, process data
//! mapping and scaling, timing and fault budgets. Defaults are the real
//! robot's where known; see each field.

use octopus_bus::{AXIS_COUNT, AxisId};
use serde::Deserialize;
use std::path::Path;

/// One PDO entry: object index, sub-index and length in bits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PdoEntry {
    /// Object index, e.g. 0x6040.
    pub index: u16,
    /// Sub-index.
    #[serde(default)]
    pub sub: u8,
    /// Length in bits.
    pub bits: u8,
}

impl PdoEntry {
    const fn new(index: u16, sub: u8, bits: u8) -> Self {
        PdoEntry { index, sub, bits }
    }

    /// The value written to a mapping object's sub-index (CiA 301).
    pub fn mapping_value(self) -> u32 {
        (self.index as u32) << 16 | (self.sub as u32) << 8 | self.bits as u32
    }
}

/// Where the drive reports its motor current.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CurrentSource {
    /// 0x6078 current actual value.
    CurrentActual,
    /// 0x6077 torque actual value (converted with the scale).
    TorqueActual,
}

impl CurrentSource {
    /// The object index.
    pub fn index(self) -> u16 {
        match self {
            CurrentSource::CurrentActual => 0x6078,
            CurrentSource::TorqueActual => 0x6077,
        }
    }
}

/// Where one axis sits on the bus and what it must be.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveSlot {
    /// Leg 1–6.
    pub leg: u8,
    /// Actuator 1–3.
    pub actuator: u8,
    /// SubDevice position in the line (0 = nearest the MainDevice).
    pub position: u16,
    /// Expected vendor ID.
    pub vendor_id: u32,
    /// Expected product code.
    pub product_code: u32,
}

impl DriveSlot {
    /// The axis.
    pub fn axis(&self) -> AxisId {
        AxisId {
            leg: self.leg,
            actuator: self.actuator,
        }
    }
}

/// How start-up sets a drive's sync mode (0x1C32/0x1C33).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SyncPolicy {
    /// Write sync mode 2 (SYNC0) and the cycle time; if the drive aborts
    /// that as not supported (read-only 0x06010002, no such object or
    /// sub-index), read its own cycle time: equal to ours (or 0, not
    /// reported), keep SYNC0 with the drive's own parameters; different,
    /// run that drive in free run. Either way with a warning naming it.
    #[default]
    Auto,
    /// Write sync mode and cycle time; an abort stops start-up.
    Write,
    /// Do not touch 0x1C32/0x1C33: SYNC0 is configured in the ESC and the
    /// drive follows it with its own parameters (drives whose ESI makes
    /// the objects read-only).
    DriveOwn,
    /// No SYNC0 for this drive: free run, outputs taken when the frame
    /// passes.
    FreeRun,
}

/// A drive model: how drives with one vendor ID and product code are
/// talked to. A `[[ethercat.drive_model]]` table; drives whose identity
/// matches none use the top-level mapping and scaling.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveModel {
    /// A name for messages ("generic CiA 402 servo").
    pub name: String,
    /// Vendor ID (0x1018:01).
    pub vendor_id: u32,
    /// Product code (0x1018:02).
    pub product_code: u32,
    /// RxPDO 0x1600 entries; omitted: the top-level `rx_pdo`.
    #[serde(default)]
    pub rx_pdo: Option<Vec<PdoEntry>>,
    /// TxPDO 0x1A00 entries; omitted: the top-level `tx_pdo`.
    #[serde(default)]
    pub tx_pdo: Option<Vec<PdoEntry>>,
    /// Counts per metre; omitted: top-level / robot description.
    #[serde(default)]
    pub counts_per_m: Option<f64>,
    /// Which object carries the current; omitted: top-level.
    #[serde(default)]
    pub current_source: Option<CurrentSource>,
    /// Amperes per unit of the current object; omitted: top-level.
    #[serde(default)]
    pub current_scale_a_per_unit: Option<f64>,
    /// How to set the sync mode.
    #[serde(default)]
    pub sync: SyncPolicy,
    /// The drive's RxPDO mapping is fixed (mapping objects read-only):
    /// start-up only checks the process image size against the mapping
    /// given here instead of writing it.
    #[serde(default)]
    pub fixed_pdo_mapping: bool,
}

/// What start-up uses for one drive: its model's settings or the
/// top-level ones.
#[derive(Debug, Clone, PartialEq)]
pub struct DriveProfile {
    /// The model's name, or "default".
    pub model: String,
    /// RxPDO entries.
    pub rx_pdo: Vec<PdoEntry>,
    /// TxPDO entries.
    pub tx_pdo: Vec<PdoEntry>,
    /// Counts per metre (None: the robot description's).
    pub counts_per_m: Option<f64>,
    /// Current object.
    pub current_source: CurrentSource,
    /// Amperes per unit.
    pub current_scale_a_per_unit: f64,
    /// Sync mode policy.
    pub sync: SyncPolicy,
    /// Mapping fixed by the drive.
    pub fixed_pdo_mapping: bool,
}

/// Why a configuration was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{file}: {source}")]
    Io {
        /// The file.
        file: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// TOML syntax or schema error.
    #[error("{file}: {message}")]
    Parse {
        /// The file.
        file: String,
        /// The parser's message (names the key).
        message: String,
    },
    /// A rule about the values was broken.
    #[error("{file}: ethercat.{key}: {rule}")]
    Invalid {
        /// The file.
        file: String,
        /// The key.
        key: String,
        /// The rule broken.
        rule: String,
    },
}

/// The EtherCAT backend configuration.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EthercatConfig {
    /// Control period (s). The robot runs at 1 kHz.
    pub cycle_period_s: f64,
    /// Reply timeout of one cyclic frame (µs). Default 900: a reply later
    /// than 0.9 of a 1 kHz cycle counts as lost. Cyclic frames are never
    /// retried: the next cycle is the retry.
    pub pdu_timeout_us: u64,
    /// Reply timeout of one frame during start-up and recovery (µs):
    /// EEPROM, register, mailbox and state-change frames. Default 20 000:
    /// drives busy with their own start-up answer 1 to 8 ms late.
    pub startup_pdu_timeout_us: u64,
    /// Times a start-up, recovery or mailbox frame is sent again after its
    /// timeout before the step fails.
    pub startup_frame_retries: u32,
    /// Timeout of each AL state transition at start-up (s).
    pub state_transition_timeout_s: f64,
    /// Timeout of mailbox (SDO) replies (ms).
    pub mailbox_timeout_ms: u64,
    /// Start-up attempts when frames or mailboxes time out (each from INIT).
    pub startup_attempts: u32,
    /// Time allowed for all drives to reach "operation enabled" (s).
    pub enable_timeout_s: f64,
    /// Consecutive bad cycles (lost/late frame, wrong working counter)
    /// ridden through on the last feedback before the bus reports an error
    /// and the controller's safety reaction takes over. 3 ms at 1 kHz.
    pub bad_cycle_budget: u32,
    /// Process-data (sync manager) watchdog of every drive (ms, 1–6553):
    /// outputs older than this put the drive's outputs in safe state (and
    /// the emulated drive into SAFE-OP, AL code 0x001B). 100 ms is the ESC
    /// power-on value.
    pub sm_watchdog_ms: u32,
    /// Distributed clocks: SYNC0 at the cycle on drives that support it.
    pub dc_sync0: bool,
    /// Static drift compensation frames at start-up (ethercrab default 10 000).
    pub dc_static_sync_iterations: u32,
    /// Per-cycle DC drift compensation (with `dc_sync0`, on drives that
    /// support DC): every cyclic frame carries an FRMW of the reference
    /// clock's system time (ethercrab `tx_rx_dc`) so the other drives'
    /// clocks follow it, and the control loop's next wake-up is moved to
    /// keep the frame `dc_sync0_lead_us` before SYNC0 (see
    /// [`crate::dc`]). Off: plain `tx_rx`; the clocks only get the start-up
    /// static sync and the loop slides against SYNC0 by the crystals' rate
    /// difference (100 ppm: 0.1 ms per second).
    pub dc_drift_compensation: bool,
    /// How long before SYNC0 the cyclic frame passes the DC reference clock
    /// when the control thread wakes on its deadline (µs, 0 < lead < cycle
    /// period), with `dc_drift_compensation`; a thread that wakes late
    /// sends that much later (the schedule is not moved for it). The
    /// drives latch their outputs at SYNC0, so the frame must have passed
    /// the last drive by then despite the wake-up jitter of the control
    /// thread. Default 250: 100 µs of wake-up latency (PREEMPT_RT worst
    /// target, docs/real-robot.md section 2), about 70 µs for an 18-drive
    /// frame to cross the line at 100 Mbit/s, the rest margin.
    pub dc_sync0_lead_us: u64,
    /// SCHED_FIFO priority of the transport thread (1–99; 0: normal
    /// scheduling). Frames wait for this thread, so on a loaded machine it
    /// must preempt everything but the control loop. Needs CAP_SYS_NICE;
    /// without it the loop runs at normal priority.
    pub transport_rt_priority: u8,
    /// Re-initialise the segment automatically once the link is back.
    pub auto_reinit: bool,
    /// Judge every drive's feedback after enabling (status word, position
    /// in range and following, current in range and live once the drive
    /// moved under load; see `octopus_bus::plausibility`) and refuse the
    /// bus, naming the drive, when it fails.
    pub plausibility_check: bool,
    /// Position scaling (counts per metre); None: the robot description's.
    pub counts_per_m: Option<f64>,
    /// Actuator length at zero counts (m), per axis index.
    pub position_offset_m: [f64; AXIS_COUNT],
    /// Which object carries the current.
    pub current_source: CurrentSource,
    /// Amperes per unit of the current object. 0x6078 is in per-mille of
    /// the rated current: 2.6 A / 1000 for the robot's 400 W servos
    /// (assumed rating, see docs/robot-iii.md).
    pub current_scale_a_per_unit: f64,
    /// RxPDO 0x1600 entries (outputs).
    pub rx_pdo: Vec<PdoEntry>,
    /// TxPDO 0x1A00 entries (inputs).
    pub tx_pdo: Vec<PdoEntry>,
    /// The 18 drives. Default: axis index k at position k with the
    /// emulated drive's identity; the real drives' identity must be set
    /// here (the robot's drive model is not published).
    pub drives: Vec<DriveSlot>,
    /// Drive models by vendor/product (`[[ethercat.drive_model]]`): PDO
    /// map, scales, current source and quirks of drives we did not write.
    pub drive_model: Vec<DriveModel>,
}

/// The default outputs: control word, target position, mode of operation.
pub const DEFAULT_RX_PDO: [PdoEntry; 3] = [
    PdoEntry::new(0x6040, 0, 16),
    PdoEntry::new(0x607A, 0, 32),
    PdoEntry::new(0x6060, 0, 8),
];

/// The default inputs: status word, position, velocity, current, error code.
pub const DEFAULT_TX_PDO: [PdoEntry; 5] = [
    PdoEntry::new(0x6041, 0, 16),
    PdoEntry::new(0x6064, 0, 32),
    PdoEntry::new(0x606C, 0, 32),
    PdoEntry::new(0x6078, 0, 16),
    PdoEntry::new(0x603F, 0, 16),
];

impl Default for EthercatConfig {
    fn default() -> Self {
        EthercatConfig {
            cycle_period_s: 0.001,
            pdu_timeout_us: 900,
            startup_pdu_timeout_us: 20_000,
            startup_frame_retries: 3,
            state_transition_timeout_s: 5.0,
            mailbox_timeout_ms: 100,
            startup_attempts: 3,
            enable_timeout_s: 1.0,
            bad_cycle_budget: 3,
            sm_watchdog_ms: 100,
            dc_sync0: true,
            dc_static_sync_iterations: 10_000,
            dc_drift_compensation: true,
            dc_sync0_lead_us: 250,
            transport_rt_priority: 80,
            auto_reinit: true,
            plausibility_check: true,
            counts_per_m: None,
            position_offset_m: [0.0; AXIS_COUNT],
            current_source: CurrentSource::CurrentActual,
            current_scale_a_per_unit: 2.6 / 1000.0,
            rx_pdo: DEFAULT_RX_PDO.to_vec(),
            tx_pdo: DEFAULT_TX_PDO.to_vec(),
            drives: AxisId::all()
                .map(|a| DriveSlot {
                    leg: a.leg,
                    actuator: a.actuator,
                    position: a.index() as u16,
                    vendor_id: 0x0000_4F43,
                    product_code: 0x0000_0402,
                })
                .collect(),
            drive_model: Vec::new(),
        }
    }
}

#[derive(Deserialize)]
struct File {
    #[serde(default)]
    ethercat: EthercatConfig,
}

impl EthercatConfig {
    /// The settings start-up uses for axis index `k`'s drive: those of the
    /// drive model matching its configured identity, else the top-level.
    pub fn profile(&self, k: usize) -> DriveProfile {
        let d = &self.drives[k];
        match self
            .drive_model
            .iter()
            .find(|m| m.vendor_id == d.vendor_id && m.product_code == d.product_code)
        {
            Some(m) => DriveProfile {
                model: m.name.clone(),
                rx_pdo: m.rx_pdo.clone().unwrap_or_else(|| self.rx_pdo.clone()),
                tx_pdo: m.tx_pdo.clone().unwrap_or_else(|| self.tx_pdo.clone()),
                counts_per_m: m.counts_per_m.or(self.counts_per_m),
                current_source: m.current_source.unwrap_or(self.current_source),
                current_scale_a_per_unit: m
                    .current_scale_a_per_unit
                    .unwrap_or(self.current_scale_a_per_unit),
                sync: m.sync,
                fixed_pdo_mapping: m.fixed_pdo_mapping,
            },
            None => DriveProfile {
                model: "default".into(),
                rx_pdo: self.rx_pdo.clone(),
                tx_pdo: self.tx_pdo.clone(),
                counts_per_m: self.counts_per_m,
                current_source: self.current_source,
                current_scale_a_per_unit: self.current_scale_a_per_unit,
                sync: SyncPolicy::Auto,
                fixed_pdo_mapping: false,
            },
        }
    }

    /// Loads the `[ethercat]` table of a TOML file (missing keys: defaults).
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            file: file.clone(),
            source,
        })?;
        Self::from_toml_str(&text, &file)
    }

    /// Parses TOML text; `file` names it in errors.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, ConfigError> {
        let f: File = toml::from_str(text).map_err(|e| ConfigError::Parse {
            file: file.to_string(),
            message: e.to_string(),
        })?;
        f.ethercat.validate(file)?;
        Ok(f.ethercat)
    }

    /// Checks the rules every configuration must satisfy.
    pub fn validate(&self, file: &str) -> Result<(), ConfigError> {
        let bad = |key: &str, rule: String| ConfigError::Invalid {
            file: file.to_string(),
            key: key.to_string(),
            rule,
        };
        if !(self.cycle_period_s > 0.0 && self.cycle_period_s <= 0.1) {
            return Err(bad(
                "cycle_period_s",
                format!("{} is not in (0, 0.1] s", self.cycle_period_s),
            ));
        }
        let period_us = self.cycle_period_s * 1e6;
        if !(self.dc_sync0_lead_us > 0 && (self.dc_sync0_lead_us as f64) < period_us) {
            return Err(bad(
                "dc_sync0_lead_us",
                format!(
                    "{} is not in (0, {period_us}) µs (the cycle period)",
                    self.dc_sync0_lead_us
                ),
            ));
        }
        if self.startup_attempts == 0 {
            return Err(bad("startup_attempts", "must be at least 1".into()));
        }
        if self.transport_rt_priority > 99 {
            return Err(bad(
                "transport_rt_priority",
                format!("{} is not in 0..=99", self.transport_rt_priority),
            ));
        }
        if !(1..=6553).contains(&self.sm_watchdog_ms) {
            return Err(bad(
                "sm_watchdog_ms",
                format!("{} is not in 1..=6553 ms", self.sm_watchdog_ms),
            ));
        }
        if self.pdu_timeout_us == 0 {
            return Err(bad("pdu_timeout_us", "must be > 0".into()));
        }
        if !(self.current_scale_a_per_unit.is_finite() && self.current_scale_a_per_unit != 0.0) {
            return Err(bad(
                "current_scale_a_per_unit",
                "must be finite and non-zero".into(),
            ));
        }
        if let Some(c) = self.counts_per_m {
            if !(c.is_finite() && c > 0.0) {
                return Err(bad("counts_per_m", format!("{c} must be finite and > 0")));
            }
        }
        if self.drives.len() != AXIS_COUNT {
            return Err(bad(
                "drives",
                format!(
                    "{} drives listed, the robot has {AXIS_COUNT}",
                    self.drives.len()
                ),
            ));
        }
        let mut seen_axis = [false; AXIS_COUNT];
        let mut positions = std::collections::BTreeSet::new();
        for (i, d) in self.drives.iter().enumerate() {
            let key = format!("drives[{i}]");
            if !(1..=6).contains(&d.leg) || !(1..=3).contains(&d.actuator) {
                return Err(bad(
                    &key,
                    format!(
                        "leg {} actuator {} is not an axis (legs 1-6, actuators 1-3)",
                        d.leg, d.actuator
                    ),
                ));
            }
            let k = d.axis().index();
            if std::mem::replace(&mut seen_axis[k], true) {
                return Err(bad(&key, format!("{} is listed twice", d.axis())));
            }
            if !positions.insert(d.position) {
                return Err(bad(
                    &key,
                    format!("bus position {} is used twice", d.position),
                ));
            }
        }
        if self.startup_pdu_timeout_us < self.pdu_timeout_us {
            // ethercrab resends a frame after the start-up timeout: within
            // the cyclic deadline that would resend cyclic frames.
            return Err(bad(
                "startup_pdu_timeout_us",
                format!(
                    "{} is less than pdu_timeout_us ({}): start-up frames must wait at least as long as cyclic ones",
                    self.startup_pdu_timeout_us, self.pdu_timeout_us
                ),
            ));
        }
        if self.startup_frame_retries > 100 {
            return Err(bad(
                "startup_frame_retries",
                format!("{} is more than 100", self.startup_frame_retries),
            ));
        }
        if self.drive_model.len() > 64 {
            return Err(bad(
                "drive_model",
                format!("{} models listed, at most 64", self.drive_model.len()),
            ));
        }
        let mut ids = std::collections::BTreeSet::new();
        for (i, m) in self.drive_model.iter().enumerate() {
            let key = format!("drive_model[{i}]");
            if !ids.insert((m.vendor_id, m.product_code)) {
                return Err(bad(
                    &key,
                    format!(
                        "vendor {:#010x} product {:#010x} has a model already",
                        m.vendor_id, m.product_code
                    ),
                ));
            }
            if let Some(s) = m.current_scale_a_per_unit {
                if !(s.is_finite() && s != 0.0) {
                    return Err(bad(
                        &format!("{key}.current_scale_a_per_unit"),
                        "must be finite and non-zero".into(),
                    ));
                }
            }
            if let Some(c) = m.counts_per_m {
                if !(c.is_finite() && c > 0.0) {
                    return Err(bad(
                        &format!("{key}.counts_per_m"),
                        format!("{c} must be finite and > 0"),
                    ));
                }
            }
        }
        check_mapping(&self.rx_pdo, &self.tx_pdo, "", &bad)?;
        for (i, m) in self.drive_model.iter().enumerate() {
            let rx = m.rx_pdo.as_deref().unwrap_or(&self.rx_pdo);
            let tx = m.tx_pdo.as_deref().unwrap_or(&self.tx_pdo);
            check_mapping(rx, tx, &format!("drive_model[{i}]."), &bad)?;
        }
        Ok(())
    }
}

/// The mapping rules: required objects mapped, whole bytes, bounded.
fn check_mapping(
    rx: &[PdoEntry],
    tx: &[PdoEntry],
    prefix: &str,
    bad: &dyn Fn(&str, String) -> ConfigError,
) -> Result<(), ConfigError> {
    let rx_key = format!("{prefix}rx_pdo");
    let tx_key = format!("{prefix}tx_pdo");
    let need = |list: &[PdoEntry], index: u16, key: &str| {
        if list.iter().any(|e| e.index == index) {
            Ok(())
        } else {
            Err(bad(key, format!("must map object {index:#06x}")))
        }
    };
    need(rx, 0x6040, &rx_key)?;
    need(rx, 0x607A, &rx_key)?;
    need(tx, 0x6041, &tx_key)?;
    need(tx, 0x6064, &tx_key)?;
    for (key, list) in [(&rx_key, rx), (&tx_key, tx)] {
        if list.len() > 32 {
            return Err(bad(key, format!("{} entries, at most 32", list.len())));
        }
        for e in list.iter() {
            if e.bits % 8 != 0 || e.bits == 0 || e.bits > 64 {
                return Err(bad(
                    key,
                    format!(
                        "{:#06x}:{} has {} bits; only whole bytes up to 64 bits are supported",
                        e.index, e.sub, e.bits
                    ),
                ));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_map_each_axis_once() {
        let c = EthercatConfig::default();
        c.validate("defaults").unwrap();
        assert_eq!(
            c.drives[4].axis(),
            AxisId {
                leg: 2,
                actuator: 2
            }
        );
        assert_eq!(c.drives[4].position, 4);
    }

    #[test]
    fn toml_overrides_and_errors_name_the_key() {
        let c = EthercatConfig::from_toml_str(
            "[ethercat]\nbad_cycle_budget = 7\ncurrent_source = \"torque_actual\"\n",
            "x.toml",
        )
        .unwrap();
        assert_eq!(c.bad_cycle_budget, 7);
        assert_eq!(c.current_source, CurrentSource::TorqueActual);
        let e = EthercatConfig::from_toml_str(
            "[ethercat]\ntx_pdo = [{ index = 0x6041, bits = 16 }]\n",
            "x.toml",
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "x.toml: ethercat.tx_pdo: must map object 0x6064"
        );
        let e = EthercatConfig::from_toml_str("[ethercat]\nbogus = 1\n", "x.toml").unwrap_err();
        assert!(e.to_string().contains("bogus"), "{e}");
        let mut c = EthercatConfig::default();
        c.drives[3].position = 0;
        assert_eq!(
            c.validate("y").unwrap_err().to_string(),
            "y: ethercat.drives[3]: bus position 0 is used twice"
        );
    }

    #[test]
    fn the_example_file_spells_out_the_defaults() {
        let c = EthercatConfig::from_toml_str(
            include_str!("../ethercat.example.toml"),
            "ethercat.example.toml",
        )
        .unwrap();
        assert_eq!(c, EthercatConfig::default());
    }

    #[test]
    fn the_shipped_drive_profiles_load_and_resolve_per_drive() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/ethercat/");
        let emu = EthercatConfig::load(Path::new(&format!("{dir}emulator.toml"))).unwrap();
        let p = emu.profile(4);
        assert_eq!(p.model, "octopus emulated CSP drive (OCT-CSP-402)");
        assert_eq!(p.tx_pdo, DEFAULT_TX_PDO.to_vec());
        assert_eq!(p.current_source, CurrentSource::CurrentActual);
        let generic =
            EthercatConfig::load(Path::new(&format!("{dir}generic-cia402.toml"))).unwrap();
        let p = generic.profile(17);
        assert_eq!(p.model, "generic CiA 402 servo");
        assert_eq!(p.current_source, CurrentSource::TorqueActual);
        assert!(p.tx_pdo.iter().any(|e| e.index == 0x6077));
        assert_eq!(p.sync, SyncPolicy::Auto);
    }

    #[test]
    fn a_model_is_keyed_by_identity_and_checked_like_the_top_level() {
        let text = "[ethercat]\n[[ethercat.drive_model]]\nname = \"x\"\nvendor_id = 1\nproduct_code = 2\n\
                    tx_pdo = [{ index = 0x6041, bits = 16 }]\n";
        let e = EthercatConfig::from_toml_str(text, "m.toml").unwrap_err();
        assert_eq!(
            e.to_string(),
            "m.toml: ethercat.drive_model[0].tx_pdo: must map object 0x6064"
        );
        let text = "[ethercat]\nstartup_pdu_timeout_us = 100\n";
        let e = EthercatConfig::from_toml_str(text, "t.toml").unwrap_err();
        assert!(e.to_string().contains("startup_pdu_timeout_us"), "{e}");
        // A model for another identity leaves the drives on the defaults.
        let mut c = EthercatConfig::default();
        c.drive_model.push(DriveModel {
            name: "other".into(),
            vendor_id: 9,
            product_code: 9,
            rx_pdo: None,
            tx_pdo: None,
            counts_per_m: Some(1.0),
            current_source: None,
            current_scale_a_per_unit: None,
            sync: SyncPolicy::FreeRun,
            fixed_pdo_mapping: false,
        });
        c.validate("c").unwrap();
        assert_eq!(c.profile(0).model, "default");
        c.drives[0].vendor_id = 9;
        c.drives[0].product_code = 9;
        assert_eq!(c.profile(0).sync, SyncPolicy::FreeRun);
        assert_eq!(c.profile(0).counts_per_m, Some(1.0));
    }

    #[test]
    fn mapping_value_packs_index_sub_bits() {
        assert_eq!(PdoEntry::new(0x607A, 0, 32).mapping_value(), 0x607A_0020);
    }
}
