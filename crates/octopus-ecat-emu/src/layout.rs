//! Fixed memory layout of the emulated ESC: register addresses, mailbox and
//! process-data buffers, sync manager control bytes.

/// ESC memory size: 4 KiB registers + 4 KiB process RAM.
pub const MEMORY_SIZE: usize = 0x2000;
/// Receive mailbox (master → drive), SM0.
pub const MBX_OUT_ADDR: u16 = 0x1000;
/// Send mailbox (drive → master), SM1.
pub const MBX_IN_ADDR: u16 = 0x1080;
/// Size of each mailbox.
pub const MBX_SIZE: u16 = 128;
/// Outputs (RxPDO) buffer, SM2.
pub const OUTPUTS_ADDR: u16 = 0x1100;
/// Inputs (TxPDO) buffer, SM3.
pub const INPUTS_ADDR: u16 = 0x1180;
/// Largest process image per direction (bytes).
pub const MAX_PDO_BYTES: usize = 64;

/// SM control: mailbox, master writes, PDI interrupt.
pub const SM_CONTROL_MBX_OUT: u8 = 0x26;
/// SM control: mailbox, master reads, PDI interrupt.
pub const SM_CONTROL_MBX_IN: u8 = 0x22;
/// SM control: buffered, master writes, PDI interrupt, watchdog.
pub const SM_CONTROL_OUTPUTS: u8 = 0x64;
/// SM control: buffered, master reads, PDI interrupt.
pub const SM_CONTROL_INPUTS: u8 = 0x20;

/// Register addresses (ETG1000.4 table 31 onwards).
pub mod reg {
    /// ESC type.
    pub const TYPE: u16 = 0x0000;
    /// FMMUs supported.
    pub const FMMU_COUNT: u16 = 0x0004;
    /// SMs supported.
    pub const SM_COUNT: u16 = 0x0005;
    /// RAM size (KiB).
    pub const RAM_SIZE: u16 = 0x0006;
    /// Port descriptor.
    pub const PORT_DESC: u16 = 0x0007;
    /// ESC features supported.
    pub const SUPPORT_FLAGS: u16 = 0x0008;
    /// Configured station address.
    pub const STATION_ADDRESS: u16 = 0x0010;
    /// Configured station alias.
    pub const STATION_ALIAS: u16 = 0x0012;
    /// DL status.
    pub const DL_STATUS: u16 = 0x0110;
    /// AL control.
    pub const AL_CONTROL: u16 = 0x0120;
    /// AL status.
    pub const AL_STATUS: u16 = 0x0130;
    /// AL status code.
    pub const AL_STATUS_CODE: u16 = 0x0134;
    /// Watchdog divider.
    pub const WD_DIVIDER: u16 = 0x0400;
    /// Sync manager watchdog time.
    pub const WD_TIME_PD: u16 = 0x0420;
    /// Sync manager watchdog status.
    pub const WD_STATUS_PD: u16 = 0x0440;
    /// SII control/status.
    pub const SII_CONTROL: u16 = 0x0502;
    /// SII address.
    pub const SII_ADDRESS: u16 = 0x0504;
    /// SII data.
    pub const SII_DATA: u16 = 0x0508;
    /// FMMU 0.
    pub const FMMU0: u16 = 0x0600;
    /// SM 0.
    pub const SM0: u16 = 0x0800;
    /// DC receive time port 0.
    pub const DC_TIME_PORT0: u16 = 0x0900;
    /// DC system time.
    pub const DC_SYSTEM_TIME: u16 = 0x0910;
    /// DC receive time ECAT processing unit.
    pub const DC_RECEIVE_TIME: u16 = 0x0918;
    /// DC system time offset.
    pub const DC_SYSTEM_TIME_OFFSET: u16 = 0x0920;
    /// DC system time transmission delay.
    pub const DC_TRANSMISSION_DELAY: u16 = 0x0928;
    /// DC system time difference.
    pub const DC_SYSTEM_TIME_DIFF: u16 = 0x092C;
    /// DC sync activation.
    pub const DC_SYNC_ACTIVE: u16 = 0x0981;
    /// DC start time of cyclic operation (first SYNC0 pulse, system time).
    pub const DC_SYNC_START: u16 = 0x0990;
    /// DC SYNC0 cycle time.
    pub const DC_SYNC0_CYCLE: u16 = 0x09A0;
}
