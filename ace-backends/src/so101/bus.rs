//! The servo bus: request/response transactions over a [`Transport`], with a deadline per
//! attempt, bounded retries and resynchronisation on garbage.
//!
//! Every call is blocking. The arm runs its bus on a thread it owns, so nothing here ever
//! runs on an async executor.
//!
//! Retry policy: timeouts and corrupt replies (bad checksum, wrong length) are retried up to
//! [`BusOptions::retries`] times, each attempt starting with stale input dropped. I/O errors (a
//! vanished port) are returned at once: retrying a dead port only delays the error.

use std::fmt;
use std::io;
use std::time::{Duration, Instant};

use super::control_table::Register;
use super::protocol::{
    self, EncodeError, ParseError, Parsed, StatusFlags, StatusPacket, StatusParser,
};
use super::transport::{SerialTransport, Transport};

/// Deadlines and retries of a [`Bus`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BusOptions {
    /// How long one attempt waits for its reply (all replies, for a sync read).
    pub timeout: Duration,
    /// Further attempts after a timeout or a corrupt reply.
    pub retries: u32,
}

impl Default for BusOptions {
    /// 30 ms per attempt (a USB adapter's 16 ms latency timer plus margin), 2 retries
    /// (LeRobot's `num_retry` for observations).
    fn default() -> Self {
        BusOptions {
            timeout: Duration::from_millis(30),
            retries: 2,
        }
    }
}

/// Counters of what the bus has seen, for reports and tests.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BusStats {
    /// Requests sent (each attempt counts).
    pub requests: u64,
    /// Attempts repeated after a timeout or corrupt reply.
    pub retries: u64,
    /// Attempts that timed out.
    pub timeouts: u64,
    /// Reply candidates rejected (bad checksum, bad length, wrong data length).
    pub corrupt: u64,
    /// Well-formed replies from a servo that was not asked (skipped).
    pub stray: u64,
}

/// Why a bus transaction failed.
#[derive(Debug)]
pub enum BusError {
    /// The port failed or vanished (unplugged adapter, closed pty).
    Io(io::Error),
    /// Servo `id` did not answer within the deadline, on every attempt.
    Timeout {
        /// The servo whose reply was due.
        id: u8,
        /// Attempts made.
        attempts: u32,
    },
    /// Servo `id`'s reply was corrupt on every attempt.
    Corrupt {
        /// The servo whose reply was due.
        id: u8,
        /// What was wrong with the last one.
        detail: String,
        /// Attempts made.
        attempts: u32,
    },
    /// The request could not be encoded (a bug or an out-of-range value).
    Encode(EncodeError),
}

impl BusError {
    /// The servo the error is about, when there is one.
    pub fn id(&self) -> Option<u8> {
        match self {
            BusError::Timeout { id, .. } | BusError::Corrupt { id, .. } => Some(*id),
            _ => None,
        }
    }
}

impl fmt::Display for BusError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BusError::Io(e) => write!(f, "serial port error: {e}"),
            BusError::Timeout { id, attempts } => {
                write!(f, "servo {id} did not answer ({attempts} attempts)")
            }
            BusError::Corrupt {
                id,
                detail,
                attempts,
            } => write!(
                f,
                "servo {id}: corrupt reply ({attempts} attempts; last: {detail})"
            ),
            BusError::Encode(e) => write!(f, "cannot encode request: {e}"),
        }
    }
}

impl std::error::Error for BusError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            BusError::Io(e) => Some(e),
            BusError::Encode(e) => Some(e),
            _ => None,
        }
    }
}

impl From<io::Error> for BusError {
    fn from(e: io::Error) -> Self {
        BusError::Io(e)
    }
}

impl From<EncodeError> for BusError {
    fn from(e: EncodeError) -> Self {
        BusError::Encode(e)
    }
}

/// One failed attempt, before the retry decision.
enum AttemptError {
    Io(io::Error),
    Timeout { id: u8 },
    Corrupt { id: u8, detail: String },
}

/// A Feetech protocol-0 bus: ping, read, write, sync read and sync write.
pub struct Bus<T: Transport = SerialTransport> {
    transport: T,
    parser: StatusParser,
    options: BusOptions,
    stats: BusStats,
    rx: Vec<u8>,
}

impl<T: Transport> fmt::Debug for Bus<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Bus")
            .field("options", &self.options)
            .field("stats", &self.stats)
            .finish()
    }
}

impl Bus<SerialTransport> {
    /// Opens a serial port as a bus.
    pub fn open(port: &str, baudrate: u32, options: BusOptions) -> Result<Self, BusError> {
        Ok(Bus::new(SerialTransport::open(port, baudrate)?, options))
    }
}

impl<T: Transport> Bus<T> {
    /// A bus over `transport`.
    pub fn new(transport: T, options: BusOptions) -> Self {
        Bus {
            transport,
            parser: StatusParser::new(),
            options,
            stats: BusStats::default(),
            rx: vec![0; 1024],
        }
    }

    /// The deadlines and retries in force.
    pub fn options(&self) -> BusOptions {
        self.options
    }

    /// Changes deadlines and retries (e.g. a short timeout while scanning for ids).
    pub fn set_options(&mut self, options: BusOptions) {
        self.options = options;
    }

    /// What the bus has seen so far.
    pub fn stats(&self) -> BusStats {
        self.stats
    }

    /// The underlying transport.
    pub fn transport_mut(&mut self) -> &mut T {
        &mut self.transport
    }

    /// Sends `tx` and collects one reply per id in `ids`, in order, each with `data_len`
    /// parameter bytes; retries timeouts and corrupt replies.
    fn transact(
        &mut self,
        tx: &[u8],
        ids: &[u8],
        data_len: usize,
    ) -> Result<Vec<StatusPacket>, BusError> {
        let attempts = self.options.retries + 1;
        let mut last = None;
        for attempt in 0..attempts {
            if attempt > 0 {
                self.stats.retries += 1;
            }
            match self.attempt(tx, ids, data_len) {
                Ok(packets) => return Ok(packets),
                Err(AttemptError::Io(e)) => return Err(BusError::Io(e)),
                Err(e) => last = Some(e),
            }
        }
        Err(match last {
            Some(AttemptError::Corrupt { id, detail }) => BusError::Corrupt {
                id,
                detail,
                attempts,
            },
            Some(AttemptError::Timeout { id }) => BusError::Timeout { id, attempts },
            // Unreachable: attempts >= 1 and Io returns early.
            _ => BusError::Timeout {
                id: ids.first().copied().unwrap_or(0),
                attempts,
            },
        })
    }

    fn start_request(&mut self, tx: &[u8]) -> io::Result<()> {
        // Late replies to an earlier, abandoned request would be taken for this one.
        self.transport.clear_input()?;
        self.parser.clear();
        self.stats.requests += 1;
        self.transport.write_all(tx)
    }

    /// Reads more bytes into the parser; `Ok(false)` when the deadline passed.
    fn fill(&mut self, deadline: Instant) -> io::Result<bool> {
        let now = Instant::now();
        if now >= deadline {
            return Ok(false);
        }
        let n = self.transport.read_timeout(&mut self.rx, deadline - now)?;
        if n == 0 {
            return Ok(Instant::now() < deadline);
        }
        self.parser.feed(&self.rx[..n]);
        Ok(true)
    }

    fn attempt(
        &mut self,
        tx: &[u8],
        ids: &[u8],
        data_len: usize,
    ) -> Result<Vec<StatusPacket>, AttemptError> {
        self.start_request(tx).map_err(AttemptError::Io)?;
        let deadline = Instant::now() + self.options.timeout;
        let mut packets = Vec::with_capacity(ids.len());
        for &id in ids {
            let mut corrupt: Option<String> = None;
            loop {
                match self.parser.poll() {
                    Ok(Parsed::Complete(p)) if p.id != id => self.stats.stray += 1,
                    Ok(Parsed::Complete(p)) if p.params.len() != data_len => {
                        self.stats.corrupt += 1;
                        return Err(AttemptError::Corrupt {
                            id,
                            detail: format!("{} data bytes, expected {data_len}", p.params.len()),
                        });
                    }
                    Ok(Parsed::Complete(p)) => {
                        packets.push(p);
                        break;
                    }
                    Ok(Parsed::NeedMore(_)) => {
                        if !self.fill(deadline).map_err(AttemptError::Io)? {
                            self.stats.timeouts += 1;
                            return Err(match corrupt {
                                Some(detail) => AttemptError::Corrupt { id, detail },
                                None => AttemptError::Timeout { id },
                            });
                        }
                    }
                    Err(e) => {
                        self.stats.corrupt += 1;
                        // The due servo's own reply is broken and will not come again: fail
                        // the attempt now instead of waiting for the deadline. Other
                        // candidates are garbage; the parser has resynchronised past them.
                        if let ParseError::BadChecksum { id: bad, .. } = e
                            && bad == id
                        {
                            return Err(AttemptError::Corrupt {
                                id,
                                detail: e.to_string(),
                            });
                        }
                        corrupt = Some(e.to_string());
                    }
                }
            }
        }
        Ok(packets)
    }

    /// Sends `tx`, which gets no reply.
    fn send_only(&mut self, tx: &[u8]) -> Result<(), BusError> {
        self.start_request(tx)?;
        Ok(())
    }

    /// PING one servo; its status flags on success.
    pub fn ping(&mut self, id: u8) -> Result<StatusFlags, BusError> {
        let tx = protocol::ping(id)?;
        Ok(self.transact(&tx, &[id], 0)?[0].error)
    }

    /// Broadcast PING: every servo answers. Collects replies until the bus has been quiet for
    /// the attempt timeout; sorted by id.
    pub fn ping_broadcast(&mut self) -> Result<Vec<StatusPacket>, BusError> {
        let tx = protocol::ping(protocol::BROADCAST_ID)?;
        self.start_request(&tx)?;
        let mut found = Vec::new();
        let mut deadline = Instant::now() + self.options.timeout;
        loop {
            match self.parser.poll() {
                Ok(Parsed::Complete(p)) => {
                    found.push(p);
                    deadline = Instant::now() + self.options.timeout;
                }
                Ok(Parsed::NeedMore(_)) => {
                    if !self.fill(deadline)? {
                        break;
                    }
                }
                Err(_) => self.stats.corrupt += 1,
            }
        }
        found.sort_by_key(|p| p.id);
        found.dedup_by_key(|p| p.id);
        Ok(found)
    }

    /// READ `len` bytes at `address` from servo `id`.
    pub fn read(&mut self, id: u8, address: u8, len: u8) -> Result<StatusPacket, BusError> {
        let tx = protocol::read(id, address, len)?;
        Ok(self.transact(&tx, &[id], usize::from(len))?.remove(0))
    }

    /// READ one register; its value (sign-magnitude decoded) and the status flags.
    pub fn read_register(
        &mut self,
        id: u8,
        register: &Register,
    ) -> Result<(i32, StatusFlags), BusError> {
        let p = self.read(id, register.address, register.size)?;
        let v = p
            .register_value(register.address, register)
            .map_err(|e| BusError::Encode(e.into()))?;
        Ok((v, p.error))
    }

    /// WRITE `data` at `address` on servo `id` and wait for its acknowledgement.
    pub fn write(&mut self, id: u8, address: u8, data: &[u8]) -> Result<StatusFlags, BusError> {
        let tx = protocol::write(id, address, data)?;
        Ok(self.transact(&tx, &[id], 0)?[0].error)
    }

    /// WRITE one register (sign-magnitude encoded) and wait for the acknowledgement.
    pub fn write_register(
        &mut self,
        id: u8,
        register: &Register,
        value: i32,
    ) -> Result<StatusFlags, BusError> {
        let data = register
            .encode(value)
            .map_err(|e| BusError::Encode(e.into()))?;
        self.write(id, register.address, &data)
    }

    /// SYNC_WRITE `(id, data)` entries of `len` bytes at `address`; no reply.
    pub fn sync_write(
        &mut self,
        address: u8,
        len: u8,
        entries: &[(u8, &[u8])],
    ) -> Result<(), BusError> {
        let tx = protocol::sync_write(address, len, entries)?;
        self.send_only(&tx)
    }

    /// SYNC_WRITE one value per servo to `register`; no reply.
    pub fn sync_write_register(
        &mut self,
        register: &Register,
        values: &[(u8, i32)],
    ) -> Result<(), BusError> {
        let tx = protocol::sync_write_register(register, values)?;
        self.send_only(&tx)
    }

    /// SYNC_READ `len` bytes at `address` from each servo in `ids`; one packet per id, in
    /// order.
    pub fn sync_read(
        &mut self,
        address: u8,
        len: u8,
        ids: &[u8],
    ) -> Result<Vec<StatusPacket>, BusError> {
        let tx = protocol::sync_read(address, len, ids)?;
        self.transact(&tx, ids, usize::from(len))
    }

    /// SYNC_READ one register from each servo in `ids`: `(value, flags)` per id, in order.
    pub fn sync_read_register(
        &mut self,
        register: &Register,
        ids: &[u8],
    ) -> Result<Vec<(i32, StatusFlags)>, BusError> {
        let packets = self.sync_read(register.address, register.size, ids)?;
        packets
            .iter()
            .map(|p| {
                p.register_value(register.address, register)
                    .map(|v| (v, p.error))
                    .map_err(|e| BusError::Encode(e.into()))
            })
            .collect()
    }
}
