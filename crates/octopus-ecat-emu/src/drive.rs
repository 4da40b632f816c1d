//! The CiA 402 drive application of an emulated SubDevice: its object
//! dictionary, PDO assignment/mapping rules, and the conversion between the
//! process image (counts, per-mille) and the SI drive bus interface.

use crate::od::{Access, ObjectDictionary, abort};
use crate::sii::Identity;
use octopus_bus::cia402::{ControlWord, StatusWord};
use octopus_bus::{DriveCommand, DriveFeedback, OperationMode};

/// One mapped PDO entry: object, sub-index, length in bits.
pub type MapEntry = (u16, u8, u8);

/// Sub-index 0 must be 0 before mapping entries change (CiA 301).
pub const ABORT_SUB0_NOT_ZERO: u32 = 0x0601_0003;

/// Parameters of one emulated drive.
#[derive(Debug, Clone, PartialEq)]
pub struct DriveConfig {
    /// Identity in SII and 0x1018.
    pub identity: Identity,
    /// Station alias in SII word 4.
    pub alias: u16,
    /// Device name (SII order string and 0x1008).
    pub name: String,
    /// Position scaling (counts per metre of actuator travel).
    pub counts_per_m: f64,
    /// Rated motor current (A): 0x6075 and the per-mille base of 0x6078.
    pub rated_current_a: f64,
    /// Torque constant (N·m/A): rated torque 0x6076 = Kt · rated current.
    pub torque_constant_nm_per_a: f64,
    /// Ways this drive departs from the project's reference drive, as
    /// third-party drives do.
    pub quirks: DriveQuirks,
}

/// How an emulated drive departs from the reference drive (all off: the
/// project's own drive), so that tests can show the backend copes with
/// drives it was not written against.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DriveQuirks {
    /// 0x1C32/0x1C33 sub-indices 1 and 2 (sync mode, cycle time) are
    /// read-only, as some vendors' ESI declare them: a write is aborted
    /// with 0x06010002. The drive then follows SYNC0 on its own once the
    /// DC unit is configured (its "sync mode" object reads 2 when SYNC0
    /// runs).
    pub sync_params_read_only: bool,
    /// What the drive does with 0x6078 (current actual value).
    pub current_actual: CurrentActual,
}

/// How a drive provides 0x6078 (current actual value).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CurrentActual {
    /// Present, mappable, updated every cycle.
    #[default]
    Live,
    /// The object does not exist (mapping it aborts with 0x06020000,
    /// reading it too); 0x6077 torque actual carries the load instead.
    Absent,
    /// Present and mappable but never updated: reads 0 every cycle.
    StuckZero,
}

impl DriveConfig {
    /// A drive with the robot description's scaling and the emulated identity.
    pub fn from_description(drive: &octopus_robot::DriveParameters) -> Self {
        DriveConfig {
            identity: Identity::EMULATED,
            alias: 0,
            name: "OCT-CSP-402".to_string(),
            counts_per_m: drive.counts_per_m,
            rated_current_a: drive.rated_current_a,
            torque_constant_nm_per_a: drive.torque_constant_nm_per_a,
            quirks: DriveQuirks::default(),
        }
    }
}

/// The mapping a fresh drive has (and its SII PDO categories describe).
pub const DEFAULT_RX: [MapEntry; 2] = [(0x6040, 0, 16), (0x607A, 0, 32)];
/// The default TxPDO mapping.
pub const DEFAULT_TX: [MapEntry; 2] = [(0x6041, 0, 16), (0x6064, 0, 32)];

/// RxPDO mapping objects the drive has.
const RX_PDOS: [u16; 2] = [0x1600, 0x1601];
/// TxPDO mapping objects the drive has.
const TX_PDOS: [u16; 2] = [0x1A00, 0x1A01];
/// Entries per mapping object.
const MAX_ENTRIES: u8 = 8;

/// The drive application.
#[derive(Debug, Clone)]
pub struct Drive {
    /// Configuration.
    pub config: DriveConfig,
    /// The object dictionary.
    pub od: ObjectDictionary,
    rx_active: Vec<MapEntry>,
    tx_active: Vec<MapEntry>,
}

fn map_value(e: MapEntry) -> u32 {
    (e.0 as u32) << 16 | (e.1 as u32) << 8 | e.2 as u32
}

impl Drive {
    /// A drive just powered on, default mapping.
    pub fn new(config: DriveConfig) -> Self {
        use Access::*;
        let mut od = ObjectDictionary::default();
        od.insert(0x1000, 0, &0x0002_0192u32.to_le_bytes(), Ro, false);
        od.insert(0x1008, 0, config.name.as_bytes(), Ro, false);
        od.insert(0x1018, 0, &[4], Ro, false);
        let id = config.identity;
        for (sub, v) in [id.vendor_id, id.product_code, id.revision, id.serial]
            .into_iter()
            .enumerate()
        {
            od.insert(0x1018, sub as u8 + 1, &v.to_le_bytes(), Ro, false);
        }
        for (pdos, default) in [(RX_PDOS, &DEFAULT_RX[..]), (TX_PDOS, &DEFAULT_TX[..])] {
            for (k, &pdo) in pdos.iter().enumerate() {
                let entries: &[MapEntry] = if k == 0 { default } else { &[] };
                od.insert(pdo, 0, &[entries.len() as u8], RwPreOp, false);
                for sub in 1..=MAX_ENTRIES {
                    let v = entries
                        .get(sub as usize - 1)
                        .map(|&e| map_value(e))
                        .unwrap_or(0);
                    od.insert(pdo, sub, &v.to_le_bytes(), RwPreOp, false);
                }
            }
        }
        od.insert(0x1C00, 0, &[4], Ro, false);
        for sub in 1..=4u8 {
            od.insert(0x1C00, sub, &[sub], Ro, false);
        }
        for (assign, first) in [(0x1C12u16, RX_PDOS[0]), (0x1C13, TX_PDOS[0])] {
            od.insert(assign, 0, &[1], RwPreOp, false);
            od.insert(assign, 1, &first.to_le_bytes(), RwPreOp, false);
            od.insert(assign, 2, &0u16.to_le_bytes(), RwPreOp, false);
        }
        let sync_access = if config.quirks.sync_params_read_only {
            Ro
        } else {
            RwPreOp
        };
        for sm in [0x1C32u16, 0x1C33] {
            od.insert(sm, 0, &[2], Ro, false);
            od.insert(sm, 1, &0u16.to_le_bytes(), sync_access, false); // free run
            od.insert(sm, 2, &1_000_000u32.to_le_bytes(), sync_access, false);
        }
        od.insert(0x603F, 0, &0u16.to_le_bytes(), Ro, true);
        od.insert(0x6040, 0, &0u16.to_le_bytes(), Rw, true);
        od.insert(0x6041, 0, &0u16.to_le_bytes(), Ro, true);
        od.insert(0x6060, 0, &[0], Rw, true);
        od.insert(0x6061, 0, &[0], Ro, true);
        od.insert(0x6064, 0, &0i32.to_le_bytes(), Ro, true);
        od.insert(0x606C, 0, &0i32.to_le_bytes(), Ro, true);
        let rated_ma = (config.rated_current_a * 1000.0).round() as u32;
        let rated_mnm =
            (config.rated_current_a * config.torque_constant_nm_per_a * 1000.0).round() as u32;
        od.insert(0x6075, 0, &rated_ma.to_le_bytes(), Ro, false);
        od.insert(0x6076, 0, &rated_mnm.to_le_bytes(), Ro, false);
        od.insert(0x6077, 0, &0i16.to_le_bytes(), Ro, true);
        if config.quirks.current_actual != CurrentActual::Absent {
            od.insert(0x6078, 0, &0i16.to_le_bytes(), Ro, true);
        }
        od.insert(0x607A, 0, &0i32.to_le_bytes(), Rw, true);
        od.insert(0x6502, 0, &0x80u32.to_le_bytes(), Ro, false);
        let mut d = Drive {
            config,
            od,
            rx_active: Vec::new(),
            tx_active: Vec::new(),
        };
        d.rx_active = DEFAULT_RX.to_vec();
        d.tx_active = DEFAULT_TX.to_vec();
        d
    }

    /// SDO upload.
    pub fn sdo_read(&self, index: u16, sub: u8) -> Result<Vec<u8>, u32> {
        match self.od.get(index, sub) {
            Some(e) => Ok(e.data.clone()),
            None if self.od.has_object(index) => Err(abort::NO_SUBINDEX),
            None => Err(abort::NO_OBJECT),
        }
    }

    /// SDO download with the CiA 301 / ETG1000.6 rules for communication
    /// and mapping objects. `pre_op`: the AL state is PRE-OP.
    pub fn sdo_write(&mut self, index: u16, sub: u8, data: &[u8], pre_op: bool) -> Result<(), u32> {
        let entry = match self.od.get(index, sub) {
            Some(e) => e,
            None if self.od.has_object(index) => return Err(abort::NO_SUBINDEX),
            None => return Err(abort::NO_OBJECT),
        };
        match entry.access {
            Access::Ro => return Err(abort::READ_ONLY),
            Access::RwPreOp if !pre_op => return Err(abort::DEVICE_STATE),
            _ => {}
        }
        if data.len() != entry.data.len() {
            return Err(abort::LENGTH);
        }
        let is_mapping = RX_PDOS.contains(&index) || TX_PDOS.contains(&index);
        let is_assign = index == 0x1C12 || index == 0x1C13;
        if (is_mapping || is_assign) && sub > 0 && self.od.u8(index, 0) != 0 {
            return Err(ABORT_SUB0_NOT_ZERO);
        }
        if is_mapping && sub > 0 {
            let v = u32::from_le_bytes([data[0], data[1], data[2], data[3]]);
            let e = ((v >> 16) as u16, (v >> 8) as u8, v as u8);
            if v != 0 {
                self.check_mappable(e, RX_PDOS.contains(&index))?;
            }
        }
        if is_mapping && sub == 0 {
            let n = data[0];
            if n > MAX_ENTRIES {
                return Err(abort::VALUE_RANGE);
            }
            let mut bits = 0u32;
            for s in 1..=n {
                let v = self.od.u32(index, s);
                let e = ((v >> 16) as u16, (v >> 8) as u8, v as u8);
                self.check_mappable(e, RX_PDOS.contains(&index))?;
                bits += e.2 as u32;
            }
            if bits as usize > crate::layout::MAX_PDO_BYTES * 8 {
                return Err(abort::PDO_TOO_LONG);
            }
        }
        if is_assign && sub > 0 {
            let pdo = u16::from_le_bytes([data[0], data[1]]);
            let allowed = if index == 0x1C12 { &RX_PDOS } else { &TX_PDOS };
            if pdo != 0 && !allowed.contains(&pdo) {
                return Err(abort::VALUE_RANGE);
            }
        }
        if is_assign && sub == 0 {
            let n = data[0];
            if n > 2 {
                return Err(abort::VALUE_RANGE);
            }
            for s in 1..=n {
                if self.od.u16(index, s) == 0 {
                    return Err(abort::VALUE_RANGE);
                }
            }
        }
        self.od.set(index, sub, data);
        Ok(())
    }

    fn check_mappable(&self, e: MapEntry, rx: bool) -> Result<(), u32> {
        let Some(obj) = self.od.get(e.0, e.1) else {
            return Err(abort::NO_OBJECT);
        };
        let writable = obj.access == Access::Rw;
        if !obj.mappable || obj.data.len() * 8 != e.2 as usize || (rx && !writable) {
            return Err(abort::NOT_MAPPABLE);
        }
        Ok(())
    }

    /// The entries the assignment object `assign` (0x1C12 or 0x1C13)
    /// currently selects, in process image order.
    pub fn assigned_mapping(&self, assign: u16) -> Vec<MapEntry> {
        let mut out = Vec::new();
        for s in 1..=self.od.u8(assign, 0) {
            let pdo = self.od.u16(assign, s);
            for k in 1..=self.od.u8(pdo, 0) {
                let v = self.od.u32(pdo, k);
                out.push(((v >> 16) as u16, (v >> 8) as u8, v as u8));
            }
        }
        out
    }

    /// Freezes the configured mapping (PRE-OP → SAFE-OP) and returns its
    /// (output, input) lengths in bytes.
    pub fn activate_mapping(&mut self) -> (usize, usize) {
        self.rx_active = self.assigned_mapping(0x1C12);
        self.tx_active = self.assigned_mapping(0x1C13);
        (bytes_of(&self.rx_active), bytes_of(&self.tx_active))
    }

    /// The active RxPDO mapping (what the drive decodes).
    pub fn rx_mapping(&self) -> &[MapEntry] {
        &self.rx_active
    }

    /// The active TxPDO mapping (what the drive encodes).
    pub fn tx_mapping(&self) -> &[MapEntry] {
        &self.tx_active
    }

    /// Copies received outputs into the mapped objects.
    pub fn decode_outputs(&mut self, buf: &[u8]) {
        let mut at = 0usize;
        for &(index, sub, bits) in &self.rx_active {
            let n = bits as usize / 8;
            if let (Some(dst), Some(src)) = (self.od.raw_mut(index, sub), buf.get(at..at + n)) {
                let k = n.min(dst.len());
                dst[..k].copy_from_slice(&src[..k]);
            }
            at += n;
        }
    }

    /// Writes the mapped objects into the inputs buffer.
    pub fn encode_inputs(&self, buf: &mut [u8]) {
        let mut at = 0usize;
        for &(index, sub, bits) in &self.tx_active {
            let n = bits as usize / 8;
            if let (Some(e), Some(dst)) = (self.od.get(index, sub), buf.get_mut(at..at + n)) {
                let k = n.min(e.data.len());
                dst[..k].copy_from_slice(&e.data[..k]);
            }
            at += n;
        }
    }

    /// The command the drive's objects hold, in SI units.
    pub fn command(&self) -> DriveCommand {
        let counts = self.od.u32(0x607A, 0) as i32;
        DriveCommand {
            target_position_m: counts as f64 / self.config.counts_per_m,
            control_word: ControlWord(self.od.u16(0x6040, 0)),
            mode: if self.od.u8(0x6060, 0) as i8 == OperationMode::CyclicSyncPosition as i8 {
                OperationMode::CyclicSyncPosition
            } else {
                OperationMode::None
            },
        }
    }

    /// Stores the plant's feedback into the actual-value objects.
    pub fn apply_feedback(&mut self, fb: &DriveFeedback) {
        let cpm = self.config.counts_per_m;
        let clamp_i32 = |x: f64| x.round().clamp(i32::MIN as f64, i32::MAX as f64) as i32;
        let per_mille = (fb.current_a / self.config.rated_current_a * 1000.0)
            .round()
            .clamp(i16::MIN as f64, i16::MAX as f64) as i16;
        let mode = self.od.u8(0x6060, 0);
        self.od.set(0x6041, 0, &fb.status_word.0.to_le_bytes());
        self.od
            .set(0x6064, 0, &clamp_i32(fb.position_m * cpm).to_le_bytes());
        self.od
            .set(0x606C, 0, &clamp_i32(fb.velocity_m_s * cpm).to_le_bytes());
        if self.config.quirks.current_actual == CurrentActual::Live {
            self.od.set(0x6078, 0, &per_mille.to_le_bytes());
        }
        self.od.set(0x6077, 0, &per_mille.to_le_bytes());
        self.od.set(0x603F, 0, &fb.error_code.to_le_bytes());
        self.od.set(0x6061, 0, &[mode]);
    }

    /// The status word the drive last reported.
    pub fn status_word(&self) -> StatusWord {
        StatusWord(self.od.u16(0x6041, 0))
    }
}

fn bytes_of(m: &[MapEntry]) -> usize {
    m.iter().map(|e| e.2 as usize).sum::<usize>().div_ceil(8)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn drive() -> Drive {
        Drive::new(DriveConfig::from_description(
            &octopus_robot::RobotDescription::octopus3().drive,
        ))
    }

    fn quirky(quirks: DriveQuirks) -> Drive {
        let mut c =
            DriveConfig::from_description(&octopus_robot::RobotDescription::octopus3().drive);
        c.quirks = quirks;
        Drive::new(c)
    }

    #[test]
    fn read_only_sync_parameters_abort_writes_but_read() {
        let mut d = quirky(DriveQuirks {
            sync_params_read_only: true,
            ..DriveQuirks::default()
        });
        // CiA 301 / ETG1000.6: write of a read-only object, 0x06010002.
        assert_eq!(
            d.sdo_write(0x1C32, 1, &2u16.to_le_bytes(), true),
            Err(0x0601_0002)
        );
        assert_eq!(
            d.sdo_write(0x1C32, 2, &1_000_000u32.to_le_bytes(), true),
            Err(0x0601_0002)
        );
        assert_eq!(
            d.sdo_read(0x1C32, 2),
            Ok(1_000_000u32.to_le_bytes().to_vec())
        );
        // The reference drive takes both in PRE-OP.
        let mut r = drive();
        assert_eq!(r.sdo_write(0x1C32, 1, &2u16.to_le_bytes(), true), Ok(()));
    }

    #[test]
    fn a_drive_without_current_actual_refuses_to_map_it() {
        let mut d = quirky(DriveQuirks {
            current_actual: CurrentActual::Absent,
            ..DriveQuirks::default()
        });
        assert_eq!(d.sdo_read(0x6078, 0), Err(abort::NO_OBJECT));
        assert_eq!(d.sdo_write(0x1A00, 0, &[0], true), Ok(()));
        assert_eq!(
            d.sdo_write(0x1A00, 1, &0x6078_0010u32.to_le_bytes(), true),
            Err(abort::NO_OBJECT)
        );
        // Torque actual is there instead.
        assert_eq!(
            d.sdo_write(0x1A00, 1, &0x6077_0010u32.to_le_bytes(), true),
            Ok(())
        );
    }

    #[test]
    fn a_stuck_current_object_reads_zero_under_load() {
        let mut d = quirky(DriveQuirks {
            current_actual: CurrentActual::StuckZero,
            ..DriveQuirks::default()
        });
        let fb = DriveFeedback {
            current_a: 1.3,
            ..DriveFeedback::default()
        };
        d.apply_feedback(&fb);
        assert_eq!(d.od.u16(0x6078, 0), 0);
        // 0x6077 still carries it (per mille of rated current).
        let rated = d.config.rated_current_a;
        assert_eq!(
            d.od.u16(0x6077, 0) as i16,
            (1.3 / rated * 1000.0).round() as i16
        );
        let mut live = drive();
        live.apply_feedback(&fb);
        assert_eq!(
            live.od.u16(0x6078, 0) as i16,
            (1.3 / rated * 1000.0).round() as i16
        );
    }

    #[test]
    fn mapping_changes_follow_the_sub0_rule_and_only_in_pre_op() {
        let mut d = drive();
        let v = map_value((0x6060, 0, 8)).to_le_bytes();
        // Entries cannot change while sub 0 counts them.
        assert_eq!(d.sdo_write(0x1600, 3, &v, true), Err(ABORT_SUB0_NOT_ZERO));
        d.sdo_write(0x1600, 0, &[0], true).unwrap();
        d.sdo_write(0x1600, 3, &v, true).unwrap();
        d.sdo_write(0x1600, 0, &[3], true).unwrap();
        assert_eq!(
            d.assigned_mapping(0x1C12),
            [(0x6040, 0, 16), (0x607A, 0, 32), (0x6060, 0, 8)]
        );
        // Not in SAFE-OP.
        assert_eq!(
            d.sdo_write(0x1600, 0, &[0], false),
            Err(abort::DEVICE_STATE)
        );
        // A read-only object is not an output.
        d.sdo_write(0x1600, 0, &[0], true).unwrap();
        let sw = map_value((0x6041, 0, 16)).to_le_bytes();
        assert_eq!(d.sdo_write(0x1600, 1, &sw, true), Err(abort::NOT_MAPPABLE));
        // Wrong bit length.
        let bad = map_value((0x6040, 0, 32)).to_le_bytes();
        assert_eq!(d.sdo_write(0x1600, 1, &bad, true), Err(abort::NOT_MAPPABLE));
        assert_eq!(d.sdo_write(0x2000, 0, &[0], true), Err(abort::NO_OBJECT));
        assert_eq!(d.sdo_write(0x1000, 0, &[0; 4], true), Err(abort::READ_ONLY));
    }

    #[test]
    fn process_image_round_trips_through_counts() {
        let mut d = drive();
        let cpm = d.config.counts_per_m;
        d.activate_mapping();
        // Outputs: control word 0x000F, target 0.8 m.
        let counts = (0.8 * cpm).round() as i32;
        let mut out = vec![0x0F, 0x00];
        out.extend(counts.to_le_bytes());
        d.decode_outputs(&out);
        let c = d.command();
        assert_eq!(c.control_word, ControlWord(0x000F));
        assert!((c.target_position_m - 0.8).abs() < 1.0 / cpm);
        d.apply_feedback(&DriveFeedback {
            position_m: 0.75,
            status_word: StatusWord(0x1237),
            ..Default::default()
        });
        let mut inp = [0u8; 6];
        d.encode_inputs(&mut inp);
        assert_eq!(u16::from_le_bytes([inp[0], inp[1]]), 0x1237);
        // 0.75 m × 22 937 600 counts/m = 17 203 200 counts exactly.
        assert_eq!(
            i32::from_le_bytes([inp[2], inp[3], inp[4], inp[5]]),
            17_203_200
        );
    }

    #[test]
    fn current_is_reported_in_per_mille_of_rated_current() {
        let mut d = drive();
        d.apply_feedback(&DriveFeedback {
            current_a: -1.3,
            ..Default::default()
        });
        // -1.3 A of 2.6 A rated = -500 ‰.
        assert_eq!(d.od.u16(0x6078, 0) as i16, -500);
        assert_eq!(d.od.u32(0x6075, 0), 2600);
    }
}
