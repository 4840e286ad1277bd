//! The Feetech STS3215 control table (memory map), as typed constants.
//!
//! Addresses, sizes and sign bits follow LeRobot's `STS_SMS_SERIES_CONTROL_TABLE` and
//! `STS_SMS_SERIES_ENCODINGS_TABLE` (see `shared/reference/so101-feetech.md`). Multi-byte
//! registers are little-endian on the wire (protocol 0). Registers with a sign bit use
//! sign-magnitude encoding, not two's complement; see
//! [`encode_sign_magnitude`].
//!
//! Register names are LeRobot's, so that they can be matched against LeRobot code and logs.

use super::protocol::{ValueError, decode_sign_magnitude, encode_sign_magnitude};

/// Where a register lives, which decides whether a written value survives a power cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Area {
    /// EPROM (addresses 0..=39): persists across power cycles. Writes may need `Lock` = 0
    /// first (that effect is unverified on hardware).
    Eprom,
    /// SRAM (addresses 40..=70): lost at power-off.
    Ram,
    /// The factory area (addresses 80 and up). LeRobot writes `Maximum_Acceleration` there
    /// during `configure()`; whether it persists is unverified.
    Factory,
}

/// One entry of the control table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Register {
    /// LeRobot's name for the register, e.g. `"Goal_Position"`.
    pub name: &'static str,
    /// First byte address.
    pub address: u8,
    /// Width in bytes (1 or 2 on the STS3215).
    pub size: u8,
    /// Index of the sign bit for sign-magnitude registers, `None` for unsigned ones.
    pub sign_bit: Option<u8>,
    /// Which memory area the register lives in.
    pub area: Area,
}

impl Register {
    const fn new(name: &'static str, address: u8, size: u8, sign_bit: Option<u8>) -> Self {
        let area = if address < 40 {
            Area::Eprom
        } else if address < 80 {
            Area::Ram
        } else {
            Area::Factory
        };
        Self {
            name,
            address,
            size,
            sign_bit,
            area,
        }
    }

    /// One past the last byte address of the register (`address + size`).
    pub const fn end(&self) -> u16 {
        self.address as u16 + self.size as u16
    }

    /// The smallest value [`Register::to_raw`] accepts.
    pub const fn min_value(&self) -> i32 {
        match self.sign_bit {
            Some(bit) => -((1i32 << bit) - 1),
            None => 0,
        }
    }

    /// The largest value [`Register::to_raw`] accepts.
    pub const fn max_value(&self) -> i32 {
        match self.sign_bit {
            Some(bit) => (1i32 << bit) - 1,
            None => (1i32 << (8 * self.size as i32)) - 1,
        }
    }

    /// Converts a host value to the raw register word (sign-magnitude applied where the
    /// register has a sign bit). Fails if the value does not fit.
    pub fn to_raw(&self, value: i32) -> Result<u16, ValueError> {
        let out_of_range = ValueError::OutOfRange {
            value: i64::from(value),
            min: i64::from(self.min_value()),
            max: i64::from(self.max_value()),
        };
        if value < self.min_value() || value > self.max_value() {
            return Err(out_of_range);
        }
        let raw = match self.sign_bit {
            Some(bit) => encode_sign_magnitude(value, bit)?,
            None => value as u32,
        };
        u16::try_from(raw).map_err(|_| out_of_range)
    }

    /// Converts a raw register word to a host value (sign-magnitude decoded where the
    /// register has a sign bit).
    pub fn from_raw(&self, raw: u16) -> i32 {
        match self.sign_bit {
            Some(bit) => decode_sign_magnitude(u32::from(raw), bit),
            None => i32::from(raw),
        }
    }

    /// Encodes a host value as the register's wire bytes (`size` bytes, little-endian).
    pub fn encode(&self, value: i32) -> Result<Vec<u8>, ValueError> {
        let raw = self.to_raw(value)?;
        Ok(raw.to_le_bytes()[..usize::from(self.size)].to_vec())
    }

    /// Decodes the register's wire bytes (exactly `size` bytes, little-endian) to a host value.
    pub fn decode(&self, bytes: &[u8]) -> Result<i32, ValueError> {
        let raw = match *bytes {
            [b] if self.size == 1 => u16::from(b),
            [lo, hi] if self.size == 2 => u16::from_le_bytes([lo, hi]),
            _ => {
                return Err(ValueError::WrongWidth {
                    expected: usize::from(self.size),
                    found: bytes.len(),
                });
            }
        };
        Ok(self.from_raw(raw))
    }
}

/// `Firmware_Major_Version` (0, 1 byte, EPROM, read-only).
pub const FIRMWARE_MAJOR_VERSION: Register = Register::new("Firmware_Major_Version", 0, 1, None);
/// `Firmware_Minor_Version` (1, 1 byte, EPROM, read-only).
pub const FIRMWARE_MINOR_VERSION: Register = Register::new("Firmware_Minor_Version", 1, 1, None);
/// `Model_Number` (3, 2 bytes, EPROM, read-only); 777 for the STS3215.
pub const MODEL_NUMBER: Register = Register::new("Model_Number", 3, 2, None);
/// `ID` (5, 1 byte, EPROM).
pub const ID: Register = Register::new("ID", 5, 1, None);
/// `Baud_Rate` (6, 1 byte, EPROM): an index, see [`baud_rate_from_index`].
pub const BAUD_RATE: Register = Register::new("Baud_Rate", 6, 1, None);
/// `Return_Delay_Time` (7, 1 byte, EPROM), in units of 2 µs; LeRobot writes 0.
pub const RETURN_DELAY_TIME: Register = Register::new("Return_Delay_Time", 7, 1, None);
/// `Response_Status_Level` (8, 1 byte, EPROM): 0 = reply to READ/PING only, 1 = reply to all.
pub const RESPONSE_STATUS_LEVEL: Register = Register::new("Response_Status_Level", 8, 1, None);
/// `Min_Position_Limit` (9, 2 bytes, EPROM).
pub const MIN_POSITION_LIMIT: Register = Register::new("Min_Position_Limit", 9, 2, None);
/// `Max_Position_Limit` (11, 2 bytes, EPROM).
pub const MAX_POSITION_LIMIT: Register = Register::new("Max_Position_Limit", 11, 2, None);
/// `Max_Temperature_Limit` (13, 1 byte, EPROM).
pub const MAX_TEMPERATURE_LIMIT: Register = Register::new("Max_Temperature_Limit", 13, 1, None);
/// `Max_Voltage_Limit` (14, 1 byte, EPROM).
pub const MAX_VOLTAGE_LIMIT: Register = Register::new("Max_Voltage_Limit", 14, 1, None);
/// `Min_Voltage_Limit` (15, 1 byte, EPROM).
pub const MIN_VOLTAGE_LIMIT: Register = Register::new("Min_Voltage_Limit", 15, 1, None);
/// `Max_Torque_Limit` (16, 2 bytes, EPROM).
pub const MAX_TORQUE_LIMIT: Register = Register::new("Max_Torque_Limit", 16, 2, None);
/// `Phase` (18, 1 byte, EPROM); bit 4 (0x10) is the angle feedback mode.
pub const PHASE: Register = Register::new("Phase", 18, 1, None);
/// `Unloading_Condition` (19, 1 byte, EPROM).
pub const UNLOADING_CONDITION: Register = Register::new("Unloading_Condition", 19, 1, None);
/// `LED_Alarm_Condition` (20, 1 byte, EPROM).
pub const LED_ALARM_CONDITION: Register = Register::new("LED_Alarm_Condition", 20, 1, None);
/// `P_Coefficient` (21, 1 byte, EPROM); LeRobot writes 16.
pub const P_COEFFICIENT: Register = Register::new("P_Coefficient", 21, 1, None);
/// `D_Coefficient` (22, 1 byte, EPROM); LeRobot writes 32.
pub const D_COEFFICIENT: Register = Register::new("D_Coefficient", 22, 1, None);
/// `I_Coefficient` (23, 1 byte, EPROM); LeRobot writes 0.
pub const I_COEFFICIENT: Register = Register::new("I_Coefficient", 23, 1, None);
/// `Minimum_Startup_Force` (24, 2 bytes, EPROM).
pub const MINIMUM_STARTUP_FORCE: Register = Register::new("Minimum_Startup_Force", 24, 2, None);
/// `CW_Dead_Zone` (26, 1 byte, EPROM).
pub const CW_DEAD_ZONE: Register = Register::new("CW_Dead_Zone", 26, 1, None);
/// `CCW_Dead_Zone` (27, 1 byte, EPROM).
pub const CCW_DEAD_ZONE: Register = Register::new("CCW_Dead_Zone", 27, 1, None);
/// `Protection_Current` (28, 2 bytes, EPROM).
pub const PROTECTION_CURRENT: Register = Register::new("Protection_Current", 28, 2, None);
/// `Angular_Resolution` (30, 1 byte, EPROM).
pub const ANGULAR_RESOLUTION: Register = Register::new("Angular_Resolution", 30, 1, None);
/// `Homing_Offset` (31, 2 bytes, EPROM), sign-magnitude with the sign at bit 11.
pub const HOMING_OFFSET: Register = Register::new("Homing_Offset", 31, 2, Some(11));
/// `Operating_Mode` (33, 1 byte, EPROM): see [`OperatingMode`].
pub const OPERATING_MODE: Register = Register::new("Operating_Mode", 33, 1, None);
/// `Protective_Torque` (34, 1 byte, EPROM).
pub const PROTECTIVE_TORQUE: Register = Register::new("Protective_Torque", 34, 1, None);
/// `Protection_Time` (35, 1 byte, EPROM).
pub const PROTECTION_TIME: Register = Register::new("Protection_Time", 35, 1, None);
/// `Overload_Torque` (36, 1 byte, EPROM).
pub const OVERLOAD_TORQUE: Register = Register::new("Overload_Torque", 36, 1, None);
/// `Velocity_closed_loop_P_proportional_coefficient` (37, 1 byte, EPROM).
pub const VELOCITY_P_COEFFICIENT: Register = Register::new(
    "Velocity_closed_loop_P_proportional_coefficient",
    37,
    1,
    None,
);
/// `Over_Current_Protection_Time` (38, 1 byte, EPROM).
pub const OVER_CURRENT_PROTECTION_TIME: Register =
    Register::new("Over_Current_Protection_Time", 38, 1, None);
/// `Velocity_closed_loop_I_integral_coefficient` (39, 1 byte, EPROM).
pub const VELOCITY_I_COEFFICIENT: Register =
    Register::new("Velocity_closed_loop_I_integral_coefficient", 39, 1, None);
/// `Torque_Enable` (40, 1 byte, RAM).
pub const TORQUE_ENABLE: Register = Register::new("Torque_Enable", 40, 1, None);
/// `Acceleration` (41, 1 byte, RAM).
pub const ACCELERATION: Register = Register::new("Acceleration", 41, 1, None);
/// `Goal_Position` (42, 2 bytes, RAM), sign-magnitude with the sign at bit 15.
pub const GOAL_POSITION: Register = Register::new("Goal_Position", 42, 2, Some(15));
/// `Goal_Time` (44, 2 bytes, RAM).
pub const GOAL_TIME: Register = Register::new("Goal_Time", 44, 2, None);
/// `Goal_Velocity` (46, 2 bytes, RAM), sign-magnitude with the sign at bit 15.
pub const GOAL_VELOCITY: Register = Register::new("Goal_Velocity", 46, 2, Some(15));
/// `Torque_Limit` (48, 2 bytes, RAM).
pub const TORQUE_LIMIT: Register = Register::new("Torque_Limit", 48, 2, None);
/// `Lock` (55, 1 byte, RAM): LeRobot writes 0 with torque off and 1 with torque on.
pub const LOCK: Register = Register::new("Lock", 55, 1, None);
/// `Present_Position` (56, 2 bytes, RAM, read-only), sign-magnitude with the sign at bit 15.
pub const PRESENT_POSITION: Register = Register::new("Present_Position", 56, 2, Some(15));
/// `Present_Velocity` (58, 2 bytes, RAM, read-only), sign-magnitude with the sign at bit 15.
pub const PRESENT_VELOCITY: Register = Register::new("Present_Velocity", 58, 2, Some(15));
/// `Present_Load` (60, 2 bytes, RAM, read-only), sign-magnitude with the sign at bit 10.
pub const PRESENT_LOAD: Register = Register::new("Present_Load", 60, 2, Some(10));
/// `Present_Voltage` (62, 1 byte, RAM, read-only), in 0.1 V.
pub const PRESENT_VOLTAGE: Register = Register::new("Present_Voltage", 62, 1, None);
/// `Present_Temperature` (63, 1 byte, RAM, read-only), in °C.
pub const PRESENT_TEMPERATURE: Register = Register::new("Present_Temperature", 63, 1, None);
/// `Status` (65, 1 byte, RAM, read-only): the same bits as the status packet error byte.
pub const STATUS: Register = Register::new("Status", 65, 1, None);
/// `Moving` (66, 1 byte, RAM, read-only).
pub const MOVING: Register = Register::new("Moving", 66, 1, None);
/// `Present_Current` (69, 2 bytes, RAM, read-only).
pub const PRESENT_CURRENT: Register = Register::new("Present_Current", 69, 2, None);
/// `Maximum_Acceleration` (85, 1 byte, factory area); LeRobot writes 254.
pub const MAXIMUM_ACCELERATION: Register = Register::new("Maximum_Acceleration", 85, 1, None);

/// Every register above, in address order.
pub const ALL: &[Register] = &[
    FIRMWARE_MAJOR_VERSION,
    FIRMWARE_MINOR_VERSION,
    MODEL_NUMBER,
    ID,
    BAUD_RATE,
    RETURN_DELAY_TIME,
    RESPONSE_STATUS_LEVEL,
    MIN_POSITION_LIMIT,
    MAX_POSITION_LIMIT,
    MAX_TEMPERATURE_LIMIT,
    MAX_VOLTAGE_LIMIT,
    MIN_VOLTAGE_LIMIT,
    MAX_TORQUE_LIMIT,
    PHASE,
    UNLOADING_CONDITION,
    LED_ALARM_CONDITION,
    P_COEFFICIENT,
    D_COEFFICIENT,
    I_COEFFICIENT,
    MINIMUM_STARTUP_FORCE,
    CW_DEAD_ZONE,
    CCW_DEAD_ZONE,
    PROTECTION_CURRENT,
    ANGULAR_RESOLUTION,
    HOMING_OFFSET,
    OPERATING_MODE,
    PROTECTIVE_TORQUE,
    PROTECTION_TIME,
    OVERLOAD_TORQUE,
    VELOCITY_P_COEFFICIENT,
    OVER_CURRENT_PROTECTION_TIME,
    VELOCITY_I_COEFFICIENT,
    TORQUE_ENABLE,
    ACCELERATION,
    GOAL_POSITION,
    GOAL_TIME,
    GOAL_VELOCITY,
    TORQUE_LIMIT,
    LOCK,
    PRESENT_POSITION,
    PRESENT_VELOCITY,
    PRESENT_LOAD,
    PRESENT_VOLTAGE,
    PRESENT_TEMPERATURE,
    STATUS,
    MOVING,
    PRESENT_CURRENT,
    MAXIMUM_ACCELERATION,
];

/// Looks a register up by its LeRobot name (exact, case-sensitive).
pub fn by_name(name: &str) -> Option<Register> {
    ALL.iter().copied().find(|r| r.name == name)
}

/// Looks a register up by its first byte address.
pub fn by_address(address: u8) -> Option<Register> {
    ALL.iter().copied().find(|r| r.address == address)
}

/// Model number the STS3215 reports in [`MODEL_NUMBER`].
pub const STS3215_MODEL_NUMBER: u16 = 777;

/// Encoder ticks per revolution.
pub const STS3215_RESOLUTION: u32 = 4096;

/// Values of [`OPERATING_MODE`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum OperatingMode {
    /// Position control (what the SO-101 uses).
    Position = 0,
    /// Constant velocity.
    Velocity = 1,
    /// Open-loop PWM.
    Pwm = 2,
    /// Step mode.
    Step = 3,
}

impl OperatingMode {
    /// The register value for this mode.
    pub const fn value(self) -> u8 {
        self as u8
    }

    /// The mode for a register value, if it is one of the four known ones.
    pub const fn from_value(value: u8) -> Option<Self> {
        match value {
            0 => Some(Self::Position),
            1 => Some(Self::Velocity),
            2 => Some(Self::Pwm),
            3 => Some(Self::Step),
            _ => None,
        }
    }
}

/// The serial speed in baud for a [`BAUD_RATE`] index, per LeRobot's
/// `STS_SMS_SERIES_BAUDRATE_TABLE`. (A third-party copy of the Feetech table disagrees for
/// indices 5..=7; that is unverified.)
pub const fn baud_rate_from_index(index: u8) -> Option<u32> {
    match index {
        0 => Some(1_000_000),
        1 => Some(500_000),
        2 => Some(250_000),
        3 => Some(128_000),
        4 => Some(115_200),
        5 => Some(57_600),
        6 => Some(38_400),
        7 => Some(19_200),
        _ => None,
    }
}

/// The [`BAUD_RATE`] index for a serial speed in baud (inverse of [`baud_rate_from_index`]).
pub fn baud_rate_index(baud: u32) -> Option<u8> {
    (0u8..8).find(|&i| baud_rate_from_index(i) == Some(baud))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_is_sorted_and_non_overlapping() {
        for pair in ALL.windows(2) {
            assert!(
                pair[0].end() <= u16::from(pair[1].address),
                "{} overlaps {}",
                pair[0].name,
                pair[1].name
            );
        }
    }

    #[test]
    fn names_are_unique_and_found() {
        for reg in ALL {
            assert_eq!(by_name(reg.name), Some(*reg));
            assert_eq!(by_address(reg.address), Some(*reg));
        }
        assert_eq!(by_name("goal_position"), None);
    }

    #[test]
    fn addresses_from_reference() {
        let expect: &[(&Register, u8, u8)] = &[
            (&RETURN_DELAY_TIME, 7, 1),
            (&MIN_POSITION_LIMIT, 9, 2),
            (&MAX_POSITION_LIMIT, 11, 2),
            (&P_COEFFICIENT, 21, 1),
            (&D_COEFFICIENT, 22, 1),
            (&I_COEFFICIENT, 23, 1),
            (&HOMING_OFFSET, 31, 2),
            (&OPERATING_MODE, 33, 1),
            (&TORQUE_ENABLE, 40, 1),
            (&ACCELERATION, 41, 1),
            (&GOAL_POSITION, 42, 2),
            (&LOCK, 55, 1),
            (&PRESENT_POSITION, 56, 2),
            (&PRESENT_LOAD, 60, 2),
            (&PRESENT_VOLTAGE, 62, 1),
            (&PRESENT_TEMPERATURE, 63, 1),
            (&STATUS, 65, 1),
            (&PRESENT_CURRENT, 69, 2),
        ];
        for (reg, addr, size) in expect {
            assert_eq!((reg.address, reg.size), (*addr, *size), "{}", reg.name);
        }
        assert_eq!(HOMING_OFFSET.area, Area::Eprom);
        assert_eq!(TORQUE_ENABLE.area, Area::Ram);
        assert_eq!(MAXIMUM_ACCELERATION.area, Area::Factory);
    }

    #[test]
    fn register_encode_decode() {
        assert_eq!(GOAL_POSITION.encode(2048).unwrap(), vec![0x00, 0x08]);
        assert_eq!(GOAL_VELOCITY.encode(-100).unwrap(), vec![0x64, 0x80]);
        assert_eq!(HOMING_OFFSET.encode(-500).unwrap(), vec![0xF4, 0x09]);
        assert_eq!(HOMING_OFFSET.encode(2047).unwrap(), vec![0xFF, 0x07]);
        assert!(HOMING_OFFSET.encode(2048).is_err());
        assert!(HOMING_OFFSET.encode(-2048).is_err());
        assert_eq!(PRESENT_LOAD.decode(&[0x10, 0x04]).unwrap(), -16);
        assert_eq!(TORQUE_ENABLE.encode(1).unwrap(), vec![1]);
        assert!(TORQUE_ENABLE.encode(256).is_err());
        assert!(TORQUE_ENABLE.encode(-1).is_err());
        assert_eq!(MODEL_NUMBER.decode(&[0x09, 0x03]).unwrap(), 777);
        assert!(MODEL_NUMBER.decode(&[0x09]).is_err());
        assert_eq!(MAX_TORQUE_LIMIT.max_value(), 65535);
        for reg in ALL {
            for v in [reg.min_value(), 0, reg.max_value()] {
                let bytes = reg.encode(v).unwrap();
                assert_eq!(bytes.len(), usize::from(reg.size));
                assert_eq!(reg.decode(&bytes).unwrap(), v, "{}", reg.name);
            }
        }
    }

    #[test]
    fn baud_table() {
        assert_eq!(baud_rate_from_index(0), Some(1_000_000));
        assert_eq!(baud_rate_index(1_000_000), Some(0));
        assert_eq!(baud_rate_index(57_600), Some(5));
        assert_eq!(baud_rate_index(1_234_567), None);
        assert_eq!(OperatingMode::from_value(0), Some(OperatingMode::Position));
        assert_eq!(OperatingMode::from_value(4), None);
    }
}
