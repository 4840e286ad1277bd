//! The SO-101's bus sequences on top of [`Bus`]: the connect handshake, the EPROM check against
//! a calibration, LeRobot's configure sequence, torque on/off and the per-cycle state read.
//!
//! Blocking, like the bus. Errors become [`ace_core::Error`] here, in one place
//! ([`bus_error`]), with the joint named whenever a servo id is known.

use std::time::Duration;

use ace_core::{Error, ErrorKind, Result};

use super::bus::{Bus, BusError, BusOptions};
use super::calibration::{Calibration, IDS, MOTORS, Mismatch};
use super::control_table as ct;
use super::protocol::StatusFlags;

/// The joint name of servo `id`, or `"id N"` for an unknown one.
pub fn joint_name(id: u8) -> String {
    MOTORS
        .iter()
        .find(|(_, i)| *i == id)
        .map(|(n, _)| n.to_string())
        .unwrap_or_else(|| format!("id {id}"))
}

/// Maps a bus error to the SDK's error, naming the joint. A vanished port is a hardware fault;
/// a silent servo a timeout; a corrupt line a backend error. None is marked temporary: the
/// arm turns its torque off after any of them, so a retry needs a new `connect`.
pub fn bus_error(e: BusError, operation: &'static str) -> Error {
    let joint = e.id().map(joint_name);
    let kind = match &e {
        BusError::Io(_) => ErrorKind::HardwareFault,
        BusError::Timeout { .. } => ErrorKind::Timeout,
        BusError::Corrupt { .. } => ErrorKind::Backend,
        BusError::Encode(_) => ErrorKind::Unexpected,
    };
    let message = match (&e, &joint) {
        (BusError::Io(_), _) => "the serial port failed or vanished".to_string(),
        (_, Some(j)) => format!("{j} servo: bus error"),
        _ => "bus error".to_string(),
    };
    let mut err = Error::new(kind, message).with_operation(operation);
    if let Some(j) = joint {
        err = err.with_context("joint", j);
    }
    err.with_source(e)
}

/// The status bits that stop the arm: every bit the servo defines.
pub const FAULT_BITS: StatusFlags = StatusFlags::from_bits(
    StatusFlags::VOLTAGE.bits()
        | StatusFlags::ANGLE.bits()
        | StatusFlags::OVERHEAT.bits()
        | StatusFlags::OVERCURRENT.bits()
        | StatusFlags::OVERLOAD.bits(),
);

/// What one servo reported in a cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MotorState {
    /// Servo id.
    pub id: u8,
    /// `Present_Position`, raw ticks.
    pub position: i32,
    /// `Present_Velocity`, raw (ticks/s per the memory-table doc; unverified).
    pub velocity: i32,
    /// `Present_Load`, raw (0.1 % of max torque; sign = direction).
    pub load: i32,
    /// `Present_Voltage`, 0.1 V.
    pub voltage: u8,
    /// `Present_Temperature`, °C.
    pub temperature: u8,
    /// The reply's error byte OR the `Status` register.
    pub status: StatusFlags,
}

impl MotorState {
    /// The fault bits set, if any.
    pub fn faults(&self) -> StatusFlags {
        StatusFlags::from_bits(self.status.bits() & FAULT_BITS.bits())
    }
}

/// First address and length of the block read every cycle: Present_Position (56) … Status
/// (65), so one sync read gives position, velocity, load, voltage, temperature and status.
const STATE_BLOCK: (u8, u8) = (56, 10);

/// A servo found by the handshake.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServoIdentity {
    /// Servo id.
    pub id: u8,
    /// `Model_Number` (777 = STS3215).
    pub model: u16,
    /// `Firmware_Major_Version`, `Firmware_Minor_Version`.
    pub firmware: (u8, u8),
}

/// The SO-101 on a bus: six STS3215 with ids 1..=6.
#[derive(Debug)]
pub struct Driver {
    bus: Bus,
}

impl Driver {
    /// Opens the port; no bytes are sent.
    pub fn open(port: &str, baudrate: u32, options: BusOptions) -> Result<Self> {
        let bus = Bus::open(port, baudrate, options).map_err(|e| {
            let msg = format!("cannot open serial port {port}: {e}");
            let kind = match &e {
                BusError::Io(io) if io.kind() == std::io::ErrorKind::NotFound => {
                    ErrorKind::ConfigInvalid
                }
                _ => ErrorKind::HardwareFault,
            };
            Error::new(kind, msg).with_operation("so101::open")
        })?;
        Ok(Driver { bus })
    }

    /// The bus, for tools that need raw access.
    pub fn bus(&mut self) -> &mut Bus {
        &mut self.bus
    }

    /// LeRobot's handshake: PING and Model_Number per id (all must be STS3215), then the
    /// firmware version per id (all must be equal).
    pub fn handshake(&mut self) -> Result<Vec<ServoIdentity>> {
        let op = "so101::handshake";
        let mut found = Vec::new();
        for id in IDS {
            self.bus.ping(id).map_err(|e| bus_error(e, op))?;
            let (model, _) = self
                .bus
                .read_register(id, &ct::MODEL_NUMBER)
                .map_err(|e| bus_error(e, op))?;
            if model != i32::from(ct::STS3215_MODEL_NUMBER) {
                return Err(Error::new(
                    ErrorKind::HardwareFault,
                    format!(
                        "servo {id} is model {model}, expected {} (STS3215)",
                        ct::STS3215_MODEL_NUMBER
                    ),
                )
                .with_operation(op)
                .with_context("joint", joint_name(id)));
            }
            let fw = self.bus.read(id, 0, 2).map_err(|e| bus_error(e, op))?;
            found.push(ServoIdentity {
                id,
                model: model as u16,
                firmware: (fw.params[0], fw.params[1]),
            });
        }
        if let Some(odd) = found.iter().find(|s| s.firmware != found[0].firmware) {
            return Err(Error::new(
                ErrorKind::HardwareFault,
                format!(
                    "servo {} has firmware {}.{}, servo 1 has {}.{}; all must match",
                    odd.id,
                    odd.firmware.0,
                    odd.firmware.1,
                    found[0].firmware.0,
                    found[0].firmware.1
                ),
            )
            .with_operation(op));
        }
        Ok(found)
    }

    /// Writes one register on every servo, each with an acknowledgement.
    fn write_all(&mut self, register: &ct::Register, value: i32, op: &'static str) -> Result<()> {
        for id in IDS {
            self.write(id, register, value, op)?;
        }
        Ok(())
    }

    fn write(
        &mut self,
        id: u8,
        register: &ct::Register,
        value: i32,
        op: &'static str,
    ) -> Result<()> {
        self.bus
            .write_register(id, register, value)
            .map(|_| ())
            .map_err(|e| bus_error(e, op).with_context("register", register.name))
    }

    /// Torque off and Lock cleared on every servo, as LeRobot's `disable_torque`.
    ///
    /// Best effort: a broadcast sync write first (it reaches every live servo at once, even
    /// when one of them is silent), then an acknowledged write per servo. Returns the first
    /// error after trying every servo; stops early only when the port itself is gone.
    pub fn disable_torque(&mut self) -> Result<()> {
        let op = "so101::disable_torque";
        let all = |v: i32| IDS.map(|id| (id, v));
        let mut first: Option<Error> = None;
        for reg in [&ct::TORQUE_ENABLE, &ct::LOCK] {
            if let Err(e) = self.bus.sync_write_register(reg, &all(0)) {
                let gone = matches!(e, BusError::Io(_));
                first.get_or_insert(bus_error(e, op));
                if gone {
                    return Err(first.unwrap_or_else(|| Error::unexpected("unreachable")));
                }
            }
        }
        for id in IDS {
            for reg in [&ct::TORQUE_ENABLE, &ct::LOCK] {
                if let Err(e) = self.bus.write_register(id, reg, 0) {
                    let gone = matches!(e, BusError::Io(_));
                    first.get_or_insert(bus_error(e, op));
                    if gone {
                        return Err(first.unwrap_or_else(|| Error::unexpected("unreachable")));
                    }
                    // A silent servo would fail its Lock write the same way; skip it.
                    break;
                }
            }
        }
        first.map_or(Ok(()), Err)
    }

    /// Goal = present position, then Torque_Enable 1 and Lock 1 per servo: the arm holds where
    /// it is instead of jumping to a stale goal left in RAM.
    pub fn enable_torque_holding(&mut self) -> Result<()> {
        let op = "so101::enable_torque";
        let state = self.read_state()?;
        self.hold(&state)?;
        for id in IDS {
            self.write(id, &ct::TORQUE_ENABLE, 1, op)?;
            self.write(id, &ct::LOCK, 1, op)?;
        }
        Ok(())
    }

    /// Writes each servo's present position as its goal (stops any motion in progress).
    pub fn hold(&mut self, state: &[MotorState; 6]) -> Result<()> {
        let goals: Vec<(u8, i32)> = state.iter().map(|s| (s.id, s.position)).collect();
        self.write_goals(&goals)
    }

    /// The three calibration registers of every servo: `(homing_offset, min, max)`.
    pub fn read_calibration(&mut self) -> Result<[(i32, i32, i32); 6]> {
        let op = "so101::read_calibration";
        let mut out = [(0, 0, 0); 6];
        for (i, id) in IDS.into_iter().enumerate() {
            let lim = self.bus.read(id, ct::MIN_POSITION_LIMIT.address, 4);
            let lim = lim.map_err(|e| bus_error(e, op))?;
            let (offset, _) = self
                .bus
                .read_register(id, &ct::HOMING_OFFSET)
                .map_err(|e| bus_error(e, op))?;
            let dec = |r: &ct::Register| {
                lim.register_value(ct::MIN_POSITION_LIMIT.address, r)
                    .map_err(|e| Error::unexpected(e.to_string()))
            };
            out[i] = (
                offset,
                dec(&ct::MIN_POSITION_LIMIT)?,
                dec(&ct::MAX_POSITION_LIMIT)?,
            );
        }
        Ok(out)
    }

    /// LeRobot's `is_calibrated`, without its prompt: every value the EPROM disagrees with.
    pub fn verify_calibration(&mut self, cal: &Calibration) -> Result<Vec<Mismatch>> {
        let motors = self.read_calibration()?;
        let mut out = Vec::new();
        for (((name, _), m), (offset, min, max)) in MOTORS.iter().zip(&cal.motors).zip(motors) {
            for (register, file, motor) in [
                ("Homing_Offset", m.homing_offset, offset),
                ("Min_Position_Limit", m.range_min, min),
                ("Max_Position_Limit", m.range_max, max),
            ] {
                if file != motor {
                    out.push(Mismatch {
                        joint: name,
                        register,
                        file,
                        motor,
                    });
                }
            }
        }
        Ok(out)
    }

    /// Writes a calibration to the EPROM (torque must be off). Values out of a register's
    /// range are a config error before anything is written.
    pub fn write_calibration(&mut self, cal: &Calibration) -> Result<()> {
        let op = "so101::write_calibration";
        for ((name, _), m) in MOTORS.iter().zip(&cal.motors) {
            for (reg, v) in [
                (&ct::HOMING_OFFSET, m.homing_offset),
                (&ct::MIN_POSITION_LIMIT, m.range_min),
                (&ct::MAX_POSITION_LIMIT, m.range_max),
            ] {
                reg.encode(v)
                    .map_err(|e| Error::config(format!("calibration {name} {}: {e}", reg.name)))?;
            }
        }
        for m in &cal.motors {
            self.write(m.id, &ct::HOMING_OFFSET, m.homing_offset, op)?;
            self.write(m.id, &ct::MIN_POSITION_LIMIT, m.range_min, op)?;
            self.write(m.id, &ct::MAX_POSITION_LIMIT, m.range_max, op)?;
        }
        Ok(())
    }

    /// LeRobot's `configure()` writes, torque already off: return delay 0, acceleration 254,
    /// position mode with the given gains, the gripper's torque/current limits; and, as
    /// LeRobot HEAD does, the Phase register's angle-feedback bit cleared so positions stay in
    /// 0..4095. Torque stays off (see [`Driver::enable_torque_holding`]).
    pub fn configure(&mut self, pid: (u8, u8, u8), gripper: (u16, u16, u8)) -> Result<()> {
        let op = "so101::configure";
        self.write_all(&ct::TORQUE_ENABLE, 0, op)?;
        self.write_all(&ct::LOCK, 0, op)?;
        for id in IDS {
            self.write(id, &ct::RETURN_DELAY_TIME, 0, op)?;
            self.write(id, &ct::MAXIMUM_ACCELERATION, 254, op)?;
            self.write(id, &ct::ACCELERATION, 254, op)?;
        }
        for id in IDS {
            self.write(id, &ct::OPERATING_MODE, 0, op)?;
            self.write(id, &ct::P_COEFFICIENT, i32::from(pid.0), op)?;
            self.write(id, &ct::I_COEFFICIENT, i32::from(pid.1), op)?;
            self.write(id, &ct::D_COEFFICIENT, i32::from(pid.2), op)?;
        }
        let g = IDS[super::calibration::GRIPPER];
        self.write(g, &ct::MAX_TORQUE_LIMIT, i32::from(gripper.0), op)?;
        self.write(g, &ct::PROTECTION_CURRENT, i32::from(gripper.1), op)?;
        self.write(g, &ct::OVERLOAD_TORQUE, i32::from(gripper.2), op)?;
        for id in IDS {
            let (phase, _) = self
                .bus
                .read_register(id, &ct::PHASE)
                .map_err(|e| bus_error(e, op))?;
            if phase & 0x10 != 0 {
                self.write(id, &ct::PHASE, phase & !0x10, op)?;
            }
        }
        Ok(())
    }

    /// One sync read of the state block of every servo.
    pub fn read_state(&mut self) -> Result<[MotorState; 6]> {
        let packets = self
            .bus
            .sync_read(STATE_BLOCK.0, STATE_BLOCK.1, &IDS)
            .map_err(|e| bus_error(e, "so101::read_state"))?;
        let mut out = [MotorState::default(); 6];
        for (slot, p) in out.iter_mut().zip(&packets) {
            let v = |r: &ct::Register| p.register_value(STATE_BLOCK.0, r).unwrap_or(0);
            let status = v(&ct::STATUS) as u8;
            *slot = MotorState {
                id: p.id,
                position: v(&ct::PRESENT_POSITION),
                velocity: v(&ct::PRESENT_VELOCITY),
                load: v(&ct::PRESENT_LOAD),
                voltage: v(&ct::PRESENT_VOLTAGE) as u8,
                temperature: v(&ct::PRESENT_TEMPERATURE) as u8,
                status: StatusFlags::from_bits(p.error.bits() | status),
            };
        }
        Ok(out)
    }

    /// One sync write of goal positions (raw ticks), `(id, goal)` pairs.
    pub fn write_goals(&mut self, goals: &[(u8, i32)]) -> Result<()> {
        self.bus
            .sync_write_register(&ct::GOAL_POSITION, goals)
            .map_err(|e| bus_error(e, "so101::write_goals"))
    }

    /// Sets deadlines and retries (e.g. shorter ones while torque-off sequences run).
    pub fn set_timeout(&mut self, timeout: Duration, retries: u32) {
        self.bus.set_options(BusOptions { timeout, retries });
    }
}

/// The hardware fault for the joints whose servos report fault bits, or `None`.
pub fn status_fault(state: &[MotorState; 6], operation: &'static str) -> Option<Error> {
    let bad: Vec<&MotorState> = state.iter().filter(|s| !s.faults().is_empty()).collect();
    let first = bad.first()?;
    let list = bad
        .iter()
        .map(|s| format!("{} (id {}): {}", joint_name(s.id), s.id, s.faults()))
        .collect::<Vec<_>>()
        .join("; ");
    Some(
        Error::new(
            ErrorKind::HardwareFault,
            format!("servo status: {list}; torque turned off"),
        )
        .with_operation(operation)
        .with_context("joint", joint_name(first.id))
        .with_context("status", first.faults()),
    )
}
