//! Sans-io Feetech "protocol 0" (STS/SMS series, e.g. the STS3215 in the SO-101 arm).
//!
//! Pure encode/decode: this module builds instruction packets into byte vectors and parses
//! status packets out of byte slices. It never touches a serial port, so a transport (a real
//! serial port, a pty simulator, a replayed log) drives it.
//!
//! Wire format (all multi-byte values little-endian):
//!
//! ```text
//! instruction: FF FF ID LEN INSTR P0..Pn CHK      LEN = n + 2
//! status:      FF FF ID LEN ERR   P0..Pn CHK      LEN = n + 2
//! CHK = !(ID + LEN + INSTR|ERR + P0 + .. + Pn) & 0xFF
//! ```
//!
//! Replies: PING, READ, WRITE and REG_WRITE to a single id get one status packet (READ's
//! carries the data). Nothing addressed to [`BROADCAST_ID`] gets a reply, except PING, which
//! every servo answers, and SYNC_READ, where each listed servo sends its own READ-style status
//! packet, in request order ([`split_sync_read`]). SYNC_WRITE and ACTION get no reply.
//!
//! The byte layout of every builder here is checked against Feetech's Python SDK
//! (`scservo_sdk`) by the vectors in `tools/feetech/vectors.json`.

use std::fmt;

use super::control_table::Register;

/// The two header bytes that start every packet.
pub const HEADER: [u8; 2] = [0xFF, 0xFF];
/// The broadcast id: every servo executes the instruction.
pub const BROADCAST_ID: u8 = 0xFE;
/// The largest id a status packet can carry (the SDK drops candidates with a larger id).
/// Feetech's SDK documents 0xFC (252) as the largest id to assign to a servo.
pub const MAX_UNICAST_ID: u8 = 0xFD;
/// The largest total instruction packet the SDK sends (`TXPACKET_MAX_LEN`), in bytes.
pub const MAX_TX_PACKET_LEN: usize = 250;
/// The largest `LEN` field the SDK accepts in a status packet (`RXPACKET_MAX_LEN`).
pub const MAX_STATUS_LEN_FIELD: u8 = 250;
/// The smallest status packet (`FF FF ID LEN ERR CHK`, no parameters), in bytes.
pub const MIN_STATUS_PACKET_LEN: usize = 6;

/// An instruction code.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Instruction {
    /// Ask a servo to answer with an empty status packet.
    Ping = 0x01,
    /// Read `len` bytes from `addr`.
    Read = 0x02,
    /// Write bytes starting at `addr`.
    Write = 0x03,
    /// Like WRITE, but held until an ACTION.
    RegWrite = 0x04,
    /// Execute held REG_WRITEs.
    Action = 0x05,
    /// Read the same block from several servos.
    SyncRead = 0x82,
    /// Write the same block, with a value per servo, to several servos.
    SyncWrite = 0x83,
}

impl Instruction {
    /// The instruction byte.
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// The instruction for an instruction byte, if known.
    pub const fn from_code(code: u8) -> Option<Self> {
        match code {
            0x01 => Some(Self::Ping),
            0x02 => Some(Self::Read),
            0x03 => Some(Self::Write),
            0x04 => Some(Self::RegWrite),
            0x05 => Some(Self::Action),
            0x82 => Some(Self::SyncRead),
            0x83 => Some(Self::SyncWrite),
            _ => None,
        }
    }
}

/// A value that does not fit a field, or a field of the wrong width.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ValueError {
    /// The value is outside `min..=max`.
    OutOfRange {
        /// The rejected value.
        value: i64,
        /// Smallest allowed value.
        min: i64,
        /// Largest allowed value.
        max: i64,
    },
    /// A register was decoded from the wrong number of bytes.
    WrongWidth {
        /// The register's width.
        expected: usize,
        /// The number of bytes given.
        found: usize,
    },
    /// The register does not lie inside the data block of a reply.
    NotInBlock {
        /// The block's first address.
        start: u8,
        /// The block's length in bytes.
        len: usize,
        /// The register's address.
        address: u8,
        /// The register's width.
        size: u8,
    },
}

impl fmt::Display for ValueError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::OutOfRange { value, min, max } => {
                write!(f, "value {value} out of range {min}..={max}")
            }
            Self::WrongWidth { expected, found } => {
                write!(f, "expected {expected} bytes, got {found}")
            }
            Self::NotInBlock {
                start,
                len,
                address,
                size,
            } => write!(
                f,
                "register at {address} ({size} bytes) is not inside the block {start}+{len}"
            ),
        }
    }
}

impl std::error::Error for ValueError {}

/// Why an instruction packet could not be built.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum EncodeError {
    /// 0xFF is never a valid id, and an id above [`MAX_UNICAST_ID`] is not valid where a
    /// single servo must be named.
    InvalidId(u8),
    /// The instruction needs a single servo's reply (READ) and cannot go to [`BROADCAST_ID`].
    BroadcastNotAllowed,
    /// The packet would exceed [`MAX_TX_PACKET_LEN`] bytes.
    TooLong {
        /// The length the packet would have had.
        len: usize,
    },
    /// A READ/WRITE/SYNC of zero bytes, or a sync group with no servos.
    Empty,
    /// A servo appears twice in one sync group.
    DuplicateId(u8),
    /// A sync-write entry's data is not `data_len` bytes long.
    DataLength {
        /// The servo whose entry is wrong.
        id: u8,
        /// The group's data length.
        expected: usize,
        /// The entry's length.
        found: usize,
    },
    /// A register value does not fit.
    Value(ValueError),
}

impl fmt::Display for EncodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::InvalidId(id) => write!(f, "invalid servo id {id:#04x}"),
            Self::BroadcastNotAllowed => write!(f, "instruction cannot be broadcast"),
            Self::TooLong { len } => {
                write!(f, "packet of {len} bytes exceeds {MAX_TX_PACKET_LEN}")
            }
            Self::Empty => write!(f, "empty data or id list"),
            Self::DuplicateId(id) => write!(f, "servo id {id} listed twice"),
            Self::DataLength {
                id,
                expected,
                found,
            } => write!(f, "servo {id}: {found} data bytes, expected {expected}"),
            Self::Value(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for EncodeError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Value(e) => Some(e),
            _ => None,
        }
    }
}

impl From<ValueError> for EncodeError {
    fn from(e: ValueError) -> Self {
        Self::Value(e)
    }
}

// ---------------------------------------------------------------------------------------
// Little-endian words and sign-magnitude
// ---------------------------------------------------------------------------------------

/// Splits a word into its wire bytes, low byte first.
pub const fn word_to_bytes(word: u16) -> [u8; 2] {
    word.to_le_bytes()
}

/// Joins two wire bytes, low byte first, into a word.
pub const fn bytes_to_word(lo: u8, hi: u8) -> u16 {
    u16::from_le_bytes([lo, hi])
}

/// Encodes `value` in sign-magnitude form with the sign at bit `sign_bit`: the magnitude in
/// the bits below it, the sign bit set for negative values (so `-5` with bit 15 is `0x8005`).
///
/// Fails if `|value|` needs more than `sign_bit` bits. Panics if `sign_bit > 31`.
pub fn encode_sign_magnitude(value: i32, sign_bit: u8) -> Result<u32, ValueError> {
    assert!(
        sign_bit <= 31,
        "sign bit {sign_bit} does not fit in 32 bits"
    );
    let max = (1u32 << sign_bit) - 1;
    let magnitude = value.unsigned_abs();
    if magnitude > max {
        return Err(ValueError::OutOfRange {
            value: i64::from(value),
            min: -i64::from(max),
            max: i64::from(max),
        });
    }
    Ok(if value < 0 {
        magnitude | (1 << sign_bit)
    } else {
        magnitude
    })
}

/// Decodes a sign-magnitude value with the sign at bit `sign_bit`.
///
/// Bits above the sign bit are ignored, as LeRobot's `decode_sign_magnitude` does (the
/// SDK's `SCS_TOHOST` would keep them in the magnitude). "Negative zero" decodes to 0.
/// Panics if `sign_bit > 31`.
pub fn decode_sign_magnitude(raw: u32, sign_bit: u8) -> i32 {
    assert!(
        sign_bit <= 31,
        "sign bit {sign_bit} does not fit in 32 bits"
    );
    let mask = (1u32 << sign_bit) - 1;
    // The magnitude has at most 31 bits, so it fits an i32.
    let magnitude = (raw & mask) as i32;
    if raw & (1 << sign_bit) != 0 {
        -magnitude
    } else {
        magnitude
    }
}

// ---------------------------------------------------------------------------------------
// Instruction packets
// ---------------------------------------------------------------------------------------

/// The checksum over `body`, the bytes from ID up to the last parameter:
/// `!(sum of body) & 0xFF`.
pub fn checksum(body: &[u8]) -> u8 {
    !body.iter().fold(0u8, |acc, &b| acc.wrapping_add(b))
}

/// Total size in bytes of a packet with `n_params` parameter bytes (`n_params + 6`).
pub const fn packet_len(n_params: usize) -> usize {
    n_params + MIN_STATUS_PACKET_LEN
}

fn check_target(id: u8) -> Result<(), EncodeError> {
    if id == BROADCAST_ID || id <= MAX_UNICAST_ID {
        Ok(())
    } else {
        Err(EncodeError::InvalidId(id))
    }
}

fn check_unicast(id: u8) -> Result<(), EncodeError> {
    if id == BROADCAST_ID {
        Err(EncodeError::BroadcastNotAllowed)
    } else if id > MAX_UNICAST_ID {
        Err(EncodeError::InvalidId(id))
    } else {
        Ok(())
    }
}

/// Appends the instruction packet `FF FF id LEN instruction params CHK` to `out`.
///
/// This is the raw builder: it checks only the id (not 0xFF) and the total length; the
/// per-instruction builders below also check their parameters. On error `out` is unchanged.
pub fn encode_instruction_into(
    id: u8,
    instruction: Instruction,
    params: &[u8],
    out: &mut Vec<u8>,
) -> Result<(), EncodeError> {
    check_target(id)?;
    let len = packet_len(params.len());
    if len > MAX_TX_PACKET_LEN {
        return Err(EncodeError::TooLong { len });
    }
    let start = out.len();
    out.reserve(len);
    out.extend_from_slice(&HEADER);
    // len <= 250, so params.len() + 2 fits a byte.
    out.extend_from_slice(&[id, (params.len() + 2) as u8, instruction.code()]);
    out.extend_from_slice(params);
    let chk = checksum(&out[start + 2..]);
    out.push(chk);
    Ok(())
}

/// Builds the instruction packet `FF FF id LEN instruction params CHK`.
pub fn encode_instruction(
    id: u8,
    instruction: Instruction,
    params: &[u8],
) -> Result<Vec<u8>, EncodeError> {
    let mut out = Vec::with_capacity(packet_len(params.len()));
    encode_instruction_into(id, instruction, params, &mut out)?;
    Ok(out)
}

/// PING `id`. [`BROADCAST_ID`] is allowed: every servo then answers.
pub fn ping(id: u8) -> Result<Vec<u8>, EncodeError> {
    encode_instruction(id, Instruction::Ping, &[])
}

/// READ `length` bytes starting at `address` from servo `id` (not broadcast). The reply is
/// a status packet of [`packet_len`]`(length)` bytes.
pub fn read(id: u8, address: u8, length: u8) -> Result<Vec<u8>, EncodeError> {
    check_unicast(id)?;
    if length == 0 {
        return Err(EncodeError::Empty);
    }
    if length > MAX_STATUS_LEN_FIELD - 2 {
        return Err(EncodeError::TooLong {
            len: packet_len(usize::from(length)),
        });
    }
    encode_instruction(id, Instruction::Read, &[address, length])
}

fn write_like(
    instruction: Instruction,
    id: u8,
    address: u8,
    data: &[u8],
) -> Result<Vec<u8>, EncodeError> {
    if data.is_empty() {
        return Err(EncodeError::Empty);
    }
    let mut params = Vec::with_capacity(data.len() + 1);
    params.push(address);
    params.extend_from_slice(data);
    encode_instruction(id, instruction, &params)
}

/// WRITE `data` starting at `address` on servo `id` (or [`BROADCAST_ID`], which gets no
/// reply).
pub fn write(id: u8, address: u8, data: &[u8]) -> Result<Vec<u8>, EncodeError> {
    write_like(Instruction::Write, id, address, data)
}

/// REG_WRITE `data` starting at `address` on servo `id`; it takes effect on [`action`].
pub fn reg_write(id: u8, address: u8, data: &[u8]) -> Result<Vec<u8>, EncodeError> {
    write_like(Instruction::RegWrite, id, address, data)
}

/// ACTION: execute the REG_WRITEs held by `id` (usually [`BROADCAST_ID`], no reply).
pub fn action(id: u8) -> Result<Vec<u8>, EncodeError> {
    encode_instruction(id, Instruction::Action, &[])
}

fn check_group<'a>(ids: impl Iterator<Item = &'a u8>) -> Result<(), EncodeError> {
    let mut seen = [false; 256];
    let mut any = false;
    for &id in ids {
        check_unicast(id)?;
        if std::mem::replace(&mut seen[usize::from(id)], true) {
            return Err(EncodeError::DuplicateId(id));
        }
        any = true;
    }
    if any { Ok(()) } else { Err(EncodeError::Empty) }
}

/// SYNC_WRITE: write `data_len` bytes at `address` on each servo, `entries` being
/// `(id, data)` pairs in wire order. Sent to [`BROADCAST_ID`]; no reply.
///
/// Parameters: `address, data_len, [id, d0..d(data_len-1)] × N`.
pub fn sync_write(
    address: u8,
    data_len: u8,
    entries: &[(u8, &[u8])],
) -> Result<Vec<u8>, EncodeError> {
    if data_len == 0 {
        return Err(EncodeError::Empty);
    }
    check_group(entries.iter().map(|(id, _)| id))?;
    let mut params = Vec::with_capacity(2 + entries.len() * (1 + usize::from(data_len)));
    params.extend_from_slice(&[address, data_len]);
    for &(id, data) in entries {
        if data.len() != usize::from(data_len) {
            return Err(EncodeError::DataLength {
                id,
                expected: usize::from(data_len),
                found: data.len(),
            });
        }
        params.push(id);
        params.extend_from_slice(data);
    }
    encode_instruction(BROADCAST_ID, Instruction::SyncWrite, &params)
}

/// SYNC_READ: ask each servo in `ids` for `data_len` bytes at `address`. Sent to
/// [`BROADCAST_ID`]; each servo answers with its own READ-style status packet, in the order
/// of `ids` (see [`split_sync_read`]).
///
/// Parameters: `address, data_len, id1..idN`.
pub fn sync_read(address: u8, data_len: u8, ids: &[u8]) -> Result<Vec<u8>, EncodeError> {
    if data_len == 0 {
        return Err(EncodeError::Empty);
    }
    if data_len > MAX_STATUS_LEN_FIELD - 2 {
        return Err(EncodeError::TooLong {
            len: packet_len(usize::from(data_len)),
        });
    }
    check_group(ids.iter())?;
    let mut params = Vec::with_capacity(2 + ids.len());
    params.extend_from_slice(&[address, data_len]);
    params.extend_from_slice(ids);
    encode_instruction(BROADCAST_ID, Instruction::SyncRead, &params)
}

/// READ the whole of `register` from servo `id`.
pub fn read_register(id: u8, register: &Register) -> Result<Vec<u8>, EncodeError> {
    read(id, register.address, register.size)
}

/// WRITE `value` to `register` on servo `id` (sign-magnitude and width applied).
pub fn write_register(id: u8, register: &Register, value: i32) -> Result<Vec<u8>, EncodeError> {
    write(id, register.address, &register.encode(value)?)
}

/// REG_WRITE `value` to `register` on servo `id`.
pub fn reg_write_register(id: u8, register: &Register, value: i32) -> Result<Vec<u8>, EncodeError> {
    reg_write(id, register.address, &register.encode(value)?)
}

/// SYNC_WRITE one value per servo to `register`; `values` are `(id, value)` pairs.
pub fn sync_write_register(
    register: &Register,
    values: &[(u8, i32)],
) -> Result<Vec<u8>, EncodeError> {
    let encoded = values
        .iter()
        .map(|&(id, v)| Ok((id, register.encode(v)?)))
        .collect::<Result<Vec<_>, ValueError>>()?;
    let entries: Vec<(u8, &[u8])> = encoded.iter().map(|(id, d)| (*id, d.as_slice())).collect();
    sync_write(register.address, register.size, &entries)
}

/// SYNC_READ `register` from each servo in `ids`.
pub fn sync_read_register(register: &Register, ids: &[u8]) -> Result<Vec<u8>, EncodeError> {
    sync_read(register.address, register.size, ids)
}

// ---------------------------------------------------------------------------------------
// Status packets
// ---------------------------------------------------------------------------------------

/// The error byte of a status packet, as flags. Unknown bits are kept.
#[derive(Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct StatusFlags(u8);

impl StatusFlags {
    /// Input voltage out of range (bit 0).
    pub const VOLTAGE: Self = Self(0x01);
    /// Angle / magnetic encoder sensor error (bit 1).
    pub const ANGLE: Self = Self(0x02);
    /// Overheat (bit 2).
    pub const OVERHEAT: Self = Self(0x04);
    /// Over-current, the SDK's "OverEle" (bit 3).
    pub const OVERCURRENT: Self = Self(0x08);
    /// Overload (bit 5). Bit 4 is not defined.
    pub const OVERLOAD: Self = Self(0x20);
    /// No flag set.
    pub const NONE: Self = Self(0);

    const NAMED: [(Self, &'static str); 5] = [
        (Self::VOLTAGE, "voltage"),
        (Self::ANGLE, "angle"),
        (Self::OVERHEAT, "overheat"),
        (Self::OVERCURRENT, "overcurrent"),
        (Self::OVERLOAD, "overload"),
    ];

    /// Flags from a raw error byte (all bits kept).
    pub const fn from_bits(bits: u8) -> Self {
        Self(bits)
    }

    /// The raw error byte.
    pub const fn bits(self) -> u8 {
        self.0
    }

    /// True if no bit is set.
    pub const fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// True if every bit of `other` is set in `self`.
    pub const fn contains(self, other: Self) -> bool {
        self.0 & other.0 == other.0
    }

    /// The names of the known flags that are set, in bit order.
    pub fn names(self) -> impl Iterator<Item = &'static str> {
        Self::NAMED
            .into_iter()
            .filter(move |(f, _)| self.contains(*f))
            .map(|(_, n)| n)
    }
}

impl std::ops::BitOr for StatusFlags {
    type Output = Self;
    fn bitor(self, rhs: Self) -> Self {
        Self(self.0 | rhs.0)
    }
}

impl fmt::Debug for StatusFlags {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "StatusFlags({:#04x}: {self})", self.0)
    }
}

impl fmt::Display for StatusFlags {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.is_empty() {
            return f.write_str("ok");
        }
        let mut first = true;
        for name in self.names() {
            if !first {
                f.write_str("|")?;
            }
            f.write_str(name)?;
            first = false;
        }
        let unknown = self.0 & !0x2F;
        if unknown != 0 {
            if !first {
                f.write_str("|")?;
            }
            write!(f, "unknown({unknown:#04x})")?;
        }
        Ok(())
    }
}

/// A decoded status packet (a servo's reply).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StatusPacket {
    /// The replying servo.
    pub id: u8,
    /// The error byte.
    pub error: StatusFlags,
    /// The parameters: the data for a READ reply, empty otherwise.
    pub params: Vec<u8>,
}

impl StatusPacket {
    /// Encodes this packet (what a servo, or a simulator, would send).
    pub fn encode(&self) -> Result<Vec<u8>, EncodeError> {
        encode_status(self.id, self.error, &self.params)
    }

    /// The size of this packet on the wire, in bytes.
    pub fn wire_len(&self) -> usize {
        packet_len(self.params.len())
    }

    /// Decodes `register` from the data of a READ reply whose block started at
    /// `start_address`.
    pub fn register_value(
        &self,
        start_address: u8,
        register: &Register,
    ) -> Result<i32, ValueError> {
        let not_in_block = ValueError::NotInBlock {
            start: start_address,
            len: self.params.len(),
            address: register.address,
            size: register.size,
        };
        let offset = usize::from(register.address)
            .checked_sub(usize::from(start_address))
            .ok_or(not_in_block.clone())?;
        let bytes = self
            .params
            .get(offset..offset + usize::from(register.size))
            .ok_or(not_in_block)?;
        register.decode(bytes)
    }
}

/// Builds a status packet `FF FF id LEN error params CHK`. `id` must be at most
/// [`MAX_UNICAST_ID`] and `error` at most 0x7F, or the SDK (and [`parse_status`]) would not
/// accept it.
pub fn encode_status(id: u8, error: StatusFlags, params: &[u8]) -> Result<Vec<u8>, EncodeError> {
    if id > MAX_UNICAST_ID {
        return Err(EncodeError::InvalidId(id));
    }
    if error.bits() > 0x7F {
        return Err(EncodeError::Value(ValueError::OutOfRange {
            value: i64::from(error.bits()),
            min: 0,
            max: 0x7F,
        }));
    }
    if params.len() + 2 > usize::from(MAX_STATUS_LEN_FIELD) {
        return Err(EncodeError::TooLong {
            len: packet_len(params.len()),
        });
    }
    let mut out = Vec::with_capacity(packet_len(params.len()));
    out.extend_from_slice(&HEADER);
    out.extend_from_slice(&[id, (params.len() + 2) as u8, error.bits()]);
    out.extend_from_slice(params);
    let chk = checksum(&out[2..]);
    out.push(chk);
    Ok(out)
}

/// Why [`parse_status`] returned no packet.
///
/// Every variant says how many leading bytes of the input can be dropped before trying
/// again ([`ParseError::discard`]): garbage before a header, or the first byte of a rejected
/// candidate, so that the next search resynchronises on the following `FF FF`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ParseError {
    /// No complete packet yet: at least `needed` more bytes are required.
    Incomplete {
        /// Lower bound on the number of further bytes needed.
        needed: usize,
        /// Leading bytes that are garbage and can be dropped now.
        discard: usize,
    },
    /// A header with a `LEN` field below 2 or above [`MAX_STATUS_LEN_FIELD`].
    InvalidLength {
        /// The candidate's id.
        id: u8,
        /// The `LEN` field.
        length: u8,
        /// Bytes to drop before searching again.
        discard: usize,
    },
    /// A complete candidate whose checksum does not match.
    BadChecksum {
        /// The candidate's id.
        id: u8,
        /// The checksum computed over the candidate.
        expected: u8,
        /// The checksum byte received.
        found: u8,
        /// Bytes to drop before searching again.
        discard: usize,
    },
}

impl ParseError {
    /// How many leading input bytes can be dropped before trying again.
    pub const fn discard(&self) -> usize {
        match *self {
            Self::Incomplete { discard, .. }
            | Self::InvalidLength { discard, .. }
            | Self::BadChecksum { discard, .. } => discard,
        }
    }
}

impl fmt::Display for ParseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Incomplete { needed, .. } => {
                write!(f, "incomplete status packet: need {needed} more bytes")
            }
            Self::InvalidLength { id, length, .. } => {
                write!(f, "status packet from id {id} has invalid LEN {length}")
            }
            Self::BadChecksum {
                id,
                expected,
                found,
                ..
            } => write!(
                f,
                "status packet from id {id}: checksum {found:#04x}, expected {expected:#04x}"
            ),
        }
    }
}

impl std::error::Error for ParseError {}

fn find_header(bytes: &[u8], from: usize) -> Option<usize> {
    bytes
        .get(from..)?
        .windows(2)
        .position(|w| w == HEADER)
        .map(|p| p + from)
}

/// Parses the first status packet in `bytes`, skipping any garbage before it.
///
/// On success returns the packet and the number of bytes consumed (garbage included), so
/// the next packet starts at `bytes[consumed..]`. Like the SDK, a header candidate with an
/// id above [`MAX_UNICAST_ID`] or an error byte above 0x7F is not a packet start and is
/// skipped silently. Never panics, whatever the input (suitable for fuzzing).
pub fn parse_status(bytes: &[u8]) -> Result<(StatusPacket, usize), ParseError> {
    let mut from = 0;
    loop {
        let Some(start) = find_header(bytes, from) else {
            // Keep a trailing 0xFF: it may be the first half of the next header.
            let keep = usize::from(bytes.last() == Some(&0xFF));
            return Err(ParseError::Incomplete {
                needed: MIN_STATUS_PACKET_LEN - keep,
                discard: bytes.len() - keep,
            });
        };
        let pkt = &bytes[start..];
        let incomplete = |total: usize| ParseError::Incomplete {
            needed: total - pkt.len(),
            discard: start,
        };
        let Some(&id) = pkt.get(2) else {
            return Err(incomplete(MIN_STATUS_PACKET_LEN));
        };
        if id > MAX_UNICAST_ID {
            from = start + 1;
            continue;
        }
        let Some(&length) = pkt.get(3) else {
            return Err(incomplete(MIN_STATUS_PACKET_LEN));
        };
        if !(2..=MAX_STATUS_LEN_FIELD).contains(&length) {
            return Err(ParseError::InvalidLength {
                id,
                length,
                discard: start + 1,
            });
        }
        let total = usize::from(length) + 4;
        let Some(&error) = pkt.get(4) else {
            return Err(incomplete(total));
        };
        if error > 0x7F {
            from = start + 1;
            continue;
        }
        if pkt.len() < total {
            return Err(incomplete(total));
        }
        let expected = checksum(&pkt[2..total - 1]);
        let found = pkt[total - 1];
        if expected != found {
            return Err(ParseError::BadChecksum {
                id,
                expected,
                found,
                discard: start + 1,
            });
        }
        let packet = StatusPacket {
            id,
            error: StatusFlags::from_bits(error),
            params: pkt[5..total - 1].to_vec(),
        };
        return Ok((packet, start + total));
    }
}

/// Progress of a [`StatusParser`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Parsed {
    /// A complete, checksum-valid packet.
    Complete(StatusPacket),
    /// The buffer holds no complete packet: feed at least this many more bytes.
    NeedMore(usize),
}

/// An incremental status-packet parser: [`feed`](Self::feed) it bytes as they arrive from
/// the transport and [`poll`](Self::poll) it for packets.
///
/// Garbage is dropped as it is recognised. After an error the offending candidate's first
/// byte has already been dropped, so polling again resynchronises on the next `FF FF`.
#[derive(Debug, Clone, Default)]
pub struct StatusParser {
    buf: Vec<u8>,
    discarded: u64,
}

impl StatusParser {
    /// An empty parser.
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends received bytes.
    pub fn feed(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// Extracts the next packet, if the buffer holds one.
    ///
    /// Returns `Ok(Parsed::NeedMore(n))` when more bytes are needed, and an
    /// [`ParseError::InvalidLength`] or [`ParseError::BadChecksum`] error when a candidate is
    /// rejected (never [`ParseError::Incomplete`]). Call it in a loop until `NeedMore`: one
    /// `feed` may complete several packets.
    pub fn poll(&mut self) -> Result<Parsed, ParseError> {
        match parse_status(&self.buf) {
            Ok((packet, consumed)) => {
                self.drop_front(consumed - packet.wire_len());
                self.buf.drain(..packet.wire_len());
                Ok(Parsed::Complete(packet))
            }
            Err(ParseError::Incomplete { needed, discard }) => {
                self.drop_front(discard);
                Ok(Parsed::NeedMore(needed))
            }
            Err(e) => {
                self.drop_front(e.discard());
                Err(e)
            }
        }
    }

    fn drop_front(&mut self, n: usize) {
        self.buf.drain(..n);
        self.discarded += n as u64;
    }

    /// Bytes held, waiting for the rest of a packet.
    pub fn buffered(&self) -> usize {
        self.buf.len()
    }

    /// Total bytes dropped as garbage or as the start of a rejected candidate.
    pub fn discarded(&self) -> u64 {
        self.discarded
    }

    /// Drops everything buffered (e.g. after a timeout, before the next request).
    pub fn clear(&mut self) {
        self.discarded += self.buf.len() as u64;
        self.buf.clear();
    }
}

/// Why [`split_sync_read`] failed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SyncReadError {
    /// The reply for `ids[index]` could not be parsed (or is incomplete).
    Parse {
        /// Position in the requested ids.
        index: usize,
        /// The parse error.
        error: ParseError,
    },
    /// A reply came from a servo other than the next one requested.
    UnexpectedId {
        /// Position in the requested ids.
        index: usize,
        /// The id that was due.
        expected: u8,
        /// The id that answered.
        found: u8,
    },
    /// A reply carried the wrong number of data bytes.
    DataLength {
        /// The replying servo.
        id: u8,
        /// The requested length.
        expected: usize,
        /// The length received.
        found: usize,
    },
}

impl fmt::Display for SyncReadError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Parse { index, error } => write!(f, "sync-read reply #{index}: {error}"),
            Self::UnexpectedId {
                index,
                expected,
                found,
            } => write!(
                f,
                "sync-read reply #{index} from id {found}, expected {expected}"
            ),
            Self::DataLength {
                id,
                expected,
                found,
            } => write!(
                f,
                "sync-read reply from id {id}: {found} bytes, expected {expected}"
            ),
        }
    }
}

impl std::error::Error for SyncReadError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Parse { error, .. } => Some(error),
            _ => None,
        }
    }
}

/// Splits the replies to a [`sync_read`] of `data_len` bytes from `ids` into one status
/// packet per servo, in request order. Garbage between packets is skipped.
///
/// Returns the packets and the number of bytes consumed. Strict: each reply must come from
/// the next requested id and carry exactly `data_len` bytes (the SDK instead skips replies
/// from other ids while waiting for the one it wants).
pub fn split_sync_read(
    bytes: &[u8],
    ids: &[u8],
    data_len: u8,
) -> Result<(Vec<StatusPacket>, usize), SyncReadError> {
    let mut packets = Vec::with_capacity(ids.len());
    let mut offset = 0;
    for (index, &expected) in ids.iter().enumerate() {
        let (packet, consumed) = parse_status(&bytes[offset..])
            .map_err(|error| SyncReadError::Parse { index, error })?;
        if packet.id != expected {
            return Err(SyncReadError::UnexpectedId {
                index,
                expected,
                found: packet.id,
            });
        }
        if packet.params.len() != usize::from(data_len) {
            return Err(SyncReadError::DataLength {
                id: packet.id,
                expected: usize::from(data_len),
                found: packet.params.len(),
            });
        }
        offset += consumed;
        packets.push(packet);
    }
    Ok((packets, offset))
}

#[cfg(test)]
mod tests {
    use super::super::control_table as ct;
    use super::*;

    fn hex(s: &str) -> Vec<u8> {
        let s: String = s.split_whitespace().collect();
        (0..s.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
            .collect()
    }

    #[test]
    fn checksum_examples() {
        // Reference example: WRITE id 1, Torque_Enable = 1.
        assert_eq!(write(1, 40, &[1]).unwrap(), hex("ff ff 01 04 03 28 01 ce"));
        assert_eq!(checksum(&[0x01, 0x04, 0x03, 0x28, 0x01]), 0xCE);
        assert_eq!(checksum(&[]), 0xFF);
        // Sum wraps modulo 256: 0xFF + 0x01 = 0x00 -> !0x00 = 0xFF.
        assert_eq!(checksum(&[0xFF, 0x01]), 0xFF);
        assert_eq!(ping(1).unwrap(), hex("ff ff 01 02 01 fb"));
        assert_eq!(ping(BROADCAST_ID).unwrap(), hex("ff ff fe 02 01 fe"));
        assert_eq!(action(BROADCAST_ID).unwrap(), hex("ff ff fe 02 05 fa"));
    }

    #[test]
    fn reference_sync_packets() {
        let goals: Vec<(u8, i32)> = (1..=6).map(|id| (id, 1000 + 100 * i32::from(id))).collect();
        assert_eq!(
            sync_write_register(&ct::GOAL_POSITION, &goals).unwrap(),
            hex("ff ff fe 16 83 2a 02 01 4c 04 02 b0 04 03 14 05 04 78 05 05 dc 05 06 40 06 66")
        );
        assert_eq!(
            sync_read_register(&ct::PRESENT_POSITION, &[1, 2, 3, 4, 5, 6]).unwrap(),
            hex("ff ff fe 0a 82 38 02 01 02 03 04 05 06 26")
        );
    }

    #[test]
    fn builder_validation() {
        assert_eq!(ping(0xFF), Err(EncodeError::InvalidId(0xFF)));
        assert_eq!(
            read(BROADCAST_ID, 56, 2),
            Err(EncodeError::BroadcastNotAllowed)
        );
        assert_eq!(read(1, 56, 0), Err(EncodeError::Empty));
        assert!(read(1, 0, 248).is_ok());
        assert!(matches!(read(1, 0, 249), Err(EncodeError::TooLong { .. })));
        assert_eq!(write(1, 42, &[]), Err(EncodeError::Empty));
        assert!(write(1, 0, &[0; 243]).is_ok()); // 6 + 1 + 243 = 250 bytes
        assert_eq!(
            write(1, 0, &[0; 244]),
            Err(EncodeError::TooLong { len: 251 })
        );
        assert_eq!(sync_read(56, 2, &[]), Err(EncodeError::Empty));
        assert_eq!(
            sync_read(56, 2, &[1, 2, 1]),
            Err(EncodeError::DuplicateId(1))
        );
        assert_eq!(
            sync_read(56, 2, &[1, BROADCAST_ID]),
            Err(EncodeError::BroadcastNotAllowed)
        );
        assert_eq!(
            sync_write(42, 2, &[(1, &[0, 8]), (2, &[0])]),
            Err(EncodeError::DataLength {
                id: 2,
                expected: 2,
                found: 1
            })
        );
        assert!(matches!(
            write_register(1, &ct::GOAL_POSITION, 40_000),
            Err(EncodeError::Value(ValueError::OutOfRange { .. }))
        ));
        let mut out = vec![0xAA];
        assert!(encode_instruction_into(0xFF, Instruction::Ping, &[], &mut out).is_err());
        assert_eq!(out, vec![0xAA]);
        encode_instruction_into(1, Instruction::Ping, &[], &mut out).unwrap();
        assert_eq!(out, hex("aa ff ff 01 02 01 fb"));
        for code in 0..=255u8 {
            if let Some(i) = Instruction::from_code(code) {
                assert_eq!(i.code(), code);
            }
        }
    }

    #[test]
    fn words_are_little_endian() {
        assert_eq!(word_to_bytes(777), [0x09, 0x03]);
        assert_eq!(bytes_to_word(0x09, 0x03), 777);
        assert_eq!(
            write_register(3, &ct::GOAL_POSITION, 2048).unwrap(),
            hex("ff ff 03 05 03 2a 00 08 c2")
        );
    }

    #[test]
    fn sign_magnitude_edges() {
        assert_eq!(encode_sign_magnitude(-5, 15), Ok(0x8005));
        assert_eq!(encode_sign_magnitude(0, 15), Ok(0));
        assert_eq!(encode_sign_magnitude(32767, 15), Ok(0x7FFF));
        assert_eq!(encode_sign_magnitude(-32767, 15), Ok(0xFFFF));
        assert!(encode_sign_magnitude(32768, 15).is_err());
        assert!(encode_sign_magnitude(-32768, 15).is_err());
        assert_eq!(encode_sign_magnitude(2047, 11), Ok(0x07FF));
        assert_eq!(encode_sign_magnitude(-2047, 11), Ok(0x0FFF));
        assert!(encode_sign_magnitude(2048, 11).is_err());
        assert!(encode_sign_magnitude(-2048, 11).is_err());
        assert_eq!(encode_sign_magnitude(-1023, 10), Ok(0x07FF));
        assert!(encode_sign_magnitude(1024, 10).is_err());
        assert!(encode_sign_magnitude(i32::MIN, 31).is_err());
        assert_eq!(encode_sign_magnitude(i32::MAX, 31), Ok(0x7FFF_FFFF));
        assert_eq!(encode_sign_magnitude(-i32::MAX, 31), Ok(0xFFFF_FFFF));
        assert_eq!(decode_sign_magnitude(0xFFFF_FFFF, 31), -i32::MAX);

        assert_eq!(decode_sign_magnitude(0x8005, 15), -5);
        assert_eq!(decode_sign_magnitude(0x8000, 15), 0); // "negative zero"
        assert_eq!(decode_sign_magnitude(0x0800, 11), 0);
        assert_eq!(decode_sign_magnitude(0x0FFF, 11), -2047);
        assert_eq!(decode_sign_magnitude(0x07FF, 11), 2047);
        assert_eq!(decode_sign_magnitude(0x0410, 10), -16);
        // Bits above the sign bit are ignored.
        assert_eq!(decode_sign_magnitude(0xFFFF, 11), -2047);
        assert_eq!(decode_sign_magnitude(0xF7FF, 11), 2047);
        assert_eq!(decode_sign_magnitude(0x1001, 11), 1);

        for bit in [10u8, 11, 15] {
            let max = (1i32 << bit) - 1;
            for v in [-max, -max + 1, -1, 0, 1, max - 1, max] {
                let raw = encode_sign_magnitude(v, bit).unwrap();
                assert!(raw < (1 << (bit + 1)));
                assert_eq!(decode_sign_magnitude(raw, bit), v, "bit {bit} value {v}");
            }
        }
    }

    #[test]
    fn parse_simple_and_flags() {
        let bytes = hex("ff ff 01 04 24 10 02 c4");
        let (p, n) = parse_status(&bytes).unwrap();
        assert_eq!(n, 8);
        assert_eq!(p.id, 1);
        assert_eq!(p.params, vec![0x10, 0x02]);
        assert!(p.error.contains(StatusFlags::OVERHEAT));
        assert!(p.error.contains(StatusFlags::OVERLOAD));
        assert!(!p.error.contains(StatusFlags::VOLTAGE));
        assert_eq!(p.error, StatusFlags::OVERHEAT | StatusFlags::OVERLOAD);
        assert_eq!(
            p.error.names().collect::<Vec<_>>(),
            ["overheat", "overload"]
        );
        assert_eq!(p.error.to_string(), "overheat|overload");
        assert_eq!(
            StatusFlags::from_bits(0x11).to_string(),
            "voltage|unknown(0x10)"
        );
        assert_eq!(StatusFlags::NONE.to_string(), "ok");
        assert_eq!(p.encode().unwrap(), bytes);
        assert_eq!(p.register_value(56, &ct::PRESENT_POSITION), Ok(528));
        assert!(p.register_value(56, &ct::PRESENT_VELOCITY).is_err());
        assert!(p.register_value(57, &ct::PRESENT_POSITION).is_err());
    }

    #[test]
    fn parse_short_packets() {
        let full = encode_status(1, StatusFlags::NONE, &[0x00, 0x08]).unwrap();
        for cut in 0..full.len() {
            match parse_status(&full[..cut]) {
                Err(ParseError::Incomplete { needed, discard }) => {
                    assert_eq!(discard, 0, "cut {cut}");
                    assert!(
                        needed >= 1 && cut + needed <= full.len(),
                        "cut {cut} needed {needed}"
                    );
                    if cut >= 4 {
                        assert_eq!(cut + needed, full.len());
                    }
                }
                other => panic!("cut {cut}: {other:?}"),
            }
        }
        // LEN below 2 is invalid.
        assert!(matches!(
            parse_status(&hex("ff ff 01 01 00 fd")),
            Err(ParseError::InvalidLength {
                id: 1,
                length: 1,
                discard: 1
            })
        ));
        assert!(matches!(
            parse_status(&hex("ff ff 01 fb 00")),
            Err(ParseError::InvalidLength { length: 0xFB, .. })
        ));
    }

    #[test]
    fn parse_bad_checksum() {
        let mut bytes = encode_status(1, StatusFlags::NONE, &[0x00, 0x08]).unwrap();
        *bytes.last_mut().unwrap() ^= 0x5A;
        assert_eq!(
            parse_status(&bytes),
            Err(ParseError::BadChecksum {
                id: 1,
                expected: 0xF2,
                found: 0xA8,
                discard: 1
            })
        );
    }

    #[test]
    fn parse_resyncs_on_garbage() {
        let good = encode_status(2, StatusFlags::NONE, &[0xFF, 0x0F]).unwrap();
        // Plain garbage, a lone FF, an FF FF FF run (id 0xFF is skipped), and an ERR > 0x7F.
        for prefix in [
            hex("00 13 7e"),
            hex("ff"),
            hex("ff ff ff"),
            hex("ff ff 01 04 80"),
            hex("ff ff fe"),
        ] {
            let mut bytes = prefix.clone();
            bytes.extend_from_slice(&good);
            let (p, n) = parse_status(&bytes).unwrap();
            assert_eq!((p.id, n), (2, bytes.len()), "prefix {prefix:02x?}");
            assert_eq!(p.params, vec![0xFF, 0x0F]);
        }
        // Only garbage: everything but a trailing FF may be dropped.
        assert_eq!(
            parse_status(&hex("00 01 02 ff")),
            Err(ParseError::Incomplete {
                needed: 5,
                discard: 3
            })
        );
        assert_eq!(
            parse_status(&[]),
            Err(ParseError::Incomplete {
                needed: 6,
                discard: 0
            })
        );
        // A corrupted packet followed by a good one, through the incremental parser.
        let mut bad = encode_status(1, StatusFlags::NONE, &[0x00, 0x08]).unwrap();
        bad[5] ^= 1;
        let mut parser = StatusParser::new();
        parser.feed(&bad);
        parser.feed(&hex("12 34"));
        parser.feed(&good);
        assert!(matches!(
            parser.poll(),
            Err(ParseError::BadChecksum { id: 1, .. })
        ));
        assert_eq!(
            parser.poll(),
            Ok(Parsed::Complete(StatusPacket {
                id: 2,
                error: StatusFlags::NONE,
                params: vec![0xFF, 0x0F]
            }))
        );
        assert_eq!(parser.poll(), Ok(Parsed::NeedMore(6)));
        assert_eq!(parser.buffered(), 0);
        assert_eq!(parser.discarded(), bad.len() as u64 + 2);
    }

    #[test]
    fn incremental_byte_by_byte_and_multiple_packets() {
        let mut stream = Vec::new();
        let expected: Vec<StatusPacket> = (1..=4u8)
            .map(|id| StatusPacket {
                id,
                error: if id == 3 {
                    StatusFlags::VOLTAGE
                } else {
                    StatusFlags::NONE
                },
                params: vec![id; usize::from(id) - 1],
            })
            .collect();
        for p in &expected {
            stream.extend(p.encode().unwrap());
            stream.push(0x00); // inter-packet garbage
        }
        // Whole buffer at once: several packets per feed.
        let mut parser = StatusParser::new();
        parser.feed(&stream);
        let mut got = Vec::new();
        while let Ok(Parsed::Complete(p)) = parser.poll() {
            got.push(p);
        }
        assert_eq!(got, expected);
        // One byte at a time.
        let mut parser = StatusParser::new();
        let mut got = Vec::new();
        for &b in &stream {
            parser.feed(&[b]);
            loop {
                match parser.poll().unwrap() {
                    Parsed::Complete(p) => got.push(p),
                    Parsed::NeedMore(n) => {
                        assert!(n >= 1);
                        break;
                    }
                }
            }
        }
        assert_eq!(got, expected);
        assert_eq!(parser.discarded(), 4);
        parser.feed(&[0xFF, 0xFF, 0x01]);
        parser.clear();
        assert_eq!(parser.buffered(), 0);
    }

    #[test]
    fn sync_read_reply_splitting() {
        let ids = [1u8, 2, 3, 4, 5, 6];
        let positions = [2047i32, 1024, 3000, 0, 4095, 512];
        let mut bytes = Vec::new();
        for (&id, &pos) in ids.iter().zip(&positions) {
            let data = ct::PRESENT_POSITION.encode(pos).unwrap();
            bytes.extend(encode_status(id, StatusFlags::NONE, &data).unwrap());
        }
        let (packets, consumed) = split_sync_read(&bytes, &ids, 2).unwrap();
        assert_eq!(consumed, bytes.len());
        let values: Vec<i32> = packets
            .iter()
            .map(|p| p.register_value(56, &ct::PRESENT_POSITION).unwrap())
            .collect();
        assert_eq!(values, positions);

        // Truncated: the error names the missing reply.
        let err = split_sync_read(&bytes[..bytes.len() - 3], &ids, 2).unwrap_err();
        assert!(matches!(
            err,
            SyncReadError::Parse {
                index: 5,
                error: ParseError::Incomplete { needed: 3, .. }
            }
        ));
        // Out of order.
        assert_eq!(
            split_sync_read(&bytes, &[1, 3], 2).unwrap_err(),
            SyncReadError::UnexpectedId {
                index: 1,
                expected: 3,
                found: 2
            }
        );
        // Wrong data length.
        assert!(matches!(
            split_sync_read(&bytes, &[1], 1),
            Err(SyncReadError::DataLength { id: 1, .. })
        ));
        // Extra bytes after the last reply are not consumed.
        let mut more = bytes.clone();
        more.extend(hex("ff ff"));
        assert_eq!(split_sync_read(&more, &ids, 2).unwrap().1, bytes.len());
    }

    #[test]
    fn parse_never_panics_on_small_inputs() {
        // Exhaustive over short inputs drawn from an alphabet of interesting bytes.
        let alphabet = [0x00u8, 0x01, 0x02, 0x04, 0x7F, 0x80, 0xFD, 0xFE, 0xFF];
        let mut buf = Vec::new();
        fn rec(alphabet: &[u8], buf: &mut Vec<u8>, depth: usize) {
            if let Ok((p, n)) = parse_status(buf) {
                assert!(n <= buf.len());
                assert_eq!(p.encode().unwrap(), buf[n - p.wire_len()..n]);
            } else if let Err(e) = parse_status(buf) {
                assert!(e.discard() <= buf.len());
            }
            if depth == 0 {
                return;
            }
            for &b in alphabet {
                buf.push(b);
                rec(alphabet, buf, depth - 1);
                buf.pop();
            }
        }
        rec(&alphabet, &mut buf, 6);
    }

    #[test]
    fn random_streams_resync() {
        // Deterministic xorshift noise with valid packets spliced in.
        let mut state = 0x2545_F491_4F6C_DD1Du64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let mut stream = Vec::new();
        let mut sent = Vec::new();
        for i in 0..500u32 {
            let noise = (next() % 12) as usize;
            stream.extend((0..noise).map(|_| if next() % 4 == 0 { 0xFF } else { next() as u8 }));
            let p = StatusPacket {
                id: (i % 6 + 1) as u8,
                error: StatusFlags::NONE,
                params: (i as u16).to_le_bytes().to_vec(),
            };
            stream.extend(p.encode().unwrap());
            sent.push(p);
        }
        let mut parser = StatusParser::new();
        let mut got = Vec::new();
        let mut rest = stream.as_slice();
        while !rest.is_empty() {
            let n = ((next() % 17) as usize + 1).min(rest.len());
            parser.feed(&rest[..n]);
            rest = &rest[n..];
            loop {
                match parser.poll() {
                    Ok(Parsed::Complete(p)) => got.push(p),
                    Ok(Parsed::NeedMore(_)) => break,
                    Err(e) => assert!(!matches!(e, ParseError::Incomplete { .. })),
                }
            }
            assert!(parser.buffered() <= 259);
        }
        // Noise can occasionally fake a header that swallows a real packet; nearly all
        // real packets must still come through, in order.
        let recovered = sent.iter().filter(|p| got.contains(p)).count();
        assert!(
            recovered * 100 >= sent.len() * 95,
            "{recovered}/{}",
            sent.len()
        );
    }

    /// Parity with Feetech's Python SDK: `tools/feetech/vectors.json`, recorded by
    /// `tools/feetech/gen_vectors.py`.
    mod sdk_vectors {
        use super::super::super::control_table as ct;
        use super::super::*;
        use super::hex;
        use serde_json::Value;

        fn load() -> Vec<Value> {
            let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../tools/feetech/vectors.json");
            let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
            serde_json::from_str(&text).unwrap()
        }

        fn u8f(v: &Value, key: &str) -> u8 {
            u8::try_from(v[key].as_u64().unwrap_or_else(|| panic!("{key} in {v}"))).unwrap()
        }

        fn i32f(v: &Value, key: &str) -> i32 {
            i32::try_from(v[key].as_i64().unwrap_or_else(|| panic!("{key} in {v}"))).unwrap()
        }

        fn register(v: &Value) -> Option<ct::Register> {
            v["register"]
                .as_str()
                .map(|n| ct::by_name(n).unwrap_or_else(|| panic!("unknown register {n}")))
        }

        fn encode(v: &Value) -> Vec<Vec<u8>> {
            let id = u8f(v, "id");
            let name = v["name"].as_str().unwrap();
            let mut out = Vec::new();
            match v["instruction"].as_str().unwrap() {
                "PING" => out.push(ping(id).unwrap()),
                "ACTION" => out.push(action(id).unwrap()),
                "READ" => out.push(read(id, u8f(v, "address"), u8f(v, "length")).unwrap()),
                instr @ ("WRITE" | "REG_WRITE") => {
                    let data = hex(v["data_hex"].as_str().unwrap());
                    let is_write = instr == "WRITE";
                    let address = u8f(v, "address");
                    out.push(if is_write {
                        write(id, address, &data).unwrap()
                    } else {
                        reg_write(id, address, &data).unwrap()
                    });
                    if let Some(reg) = register(v) {
                        assert_eq!(reg.address, address, "{name}");
                        let value = i32f(v, "value");
                        out.push(if is_write {
                            write_register(id, &reg, value).unwrap()
                        } else {
                            reg_write_register(id, &reg, value).unwrap()
                        });
                    }
                }
                "SYNC_WRITE" => {
                    let reg = register(v).unwrap();
                    let values: Vec<(u8, i32)> = v["entries"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .map(|e| (u8f(e, "id"), i32f(e, "value")))
                        .collect();
                    out.push(sync_write_register(&reg, &values).unwrap());
                    let data: Vec<(u8, Vec<u8>)> = values
                        .iter()
                        .map(|&(id, x)| (id, reg.encode(x).unwrap()))
                        .collect();
                    let entries: Vec<(u8, &[u8])> =
                        data.iter().map(|(id, d)| (*id, d.as_slice())).collect();
                    out.push(sync_write(u8f(v, "address"), u8f(v, "length"), &entries).unwrap());
                }
                "SYNC_READ" => {
                    let ids: Vec<u8> = v["ids"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .map(|x| u8::try_from(x.as_u64().unwrap()).unwrap())
                        .collect();
                    out.push(sync_read(u8f(v, "address"), u8f(v, "length"), &ids).unwrap());
                    let reg = ct::by_address(u8f(v, "address")).unwrap();
                    assert_eq!(reg.size, u8f(v, "length"));
                    out.push(sync_read_register(&reg, &ids).unwrap());
                }
                other => panic!("{name}: unknown instruction {other}"),
            }
            out
        }

        fn check_status(v: &Value) {
            let name = v["name"].as_str().unwrap();
            let bytes = hex(v["bytes_hex"].as_str().unwrap());
            if v.get("expected_checksum").is_some() {
                assert_eq!(v["sdk_result"], "COMM_RX_CORRUPT", "{name}");
                match parse_status(&bytes) {
                    Err(ParseError::BadChecksum {
                        expected, found, ..
                    }) => {
                        assert_eq!(expected, u8f(v, "expected_checksum"), "{name}");
                        assert_eq!(found, u8f(v, "found_checksum"), "{name}");
                    }
                    other => panic!("{name}: {other:?}"),
                }
                return;
            }
            if let Some(replies) = v["replies"].as_array() {
                assert_eq!(v["sdk_result"], "COMM_SUCCESS", "{name}");
                let ids: Vec<u8> = replies.iter().map(|r| u8f(r, "id")).collect();
                let start = u8f(v, "address");
                let (packets, consumed) = split_sync_read(&bytes, &ids, u8f(v, "length")).unwrap();
                assert_eq!(consumed, bytes.len(), "{name}");
                let reg = ct::by_address(start).unwrap();
                for (p, r) in packets.iter().zip(replies) {
                    assert_eq!(
                        p.register_value(start, &reg).unwrap(),
                        i32f(r, "value"),
                        "{name}"
                    );
                }
                return;
            }
            let (packet, consumed) = parse_status(&bytes).unwrap();
            assert_eq!(consumed, bytes.len(), "{name}");
            assert_eq!(packet.id, u8f(v, "id"), "{name}");
            assert_eq!(packet.error.bits(), u8f(v, "error"), "{name}");
            assert_eq!(
                packet.params,
                hex(v["params_hex"].as_str().unwrap()),
                "{name}"
            );
            let skipped = v["skipped"]
                .as_u64()
                .map_or(0, |s| usize::try_from(s).unwrap());
            assert_eq!(packet.encode().unwrap(), bytes[skipped..], "{name}");
            if v.get("sdk_error").is_some() {
                assert_eq!(packet.error.bits(), u8f(v, "sdk_error"), "{name}");
            }
            if let Some(value) = v["sdk_value"].as_i64() {
                let word = bytes_to_word(packet.params[0], packet.params[1]);
                assert_eq!(i64::from(word), value, "{name}");
                if let Some(signed) = v["sdk_signed"].as_i64() {
                    let decoded = decode_sign_magnitude(u32::from(word), u8f(v, "sign_bit"));
                    assert_eq!(i64::from(decoded), signed, "{name}");
                }
            }
            if let Some(result) = v["sdk_result"].as_str() {
                assert_eq!(result, "COMM_SUCCESS", "{name}");
            }
        }

        #[test]
        fn rust_matches_scservo_sdk() {
            let vectors = load();
            assert!(vectors.len() >= 20, "only {} vectors", vectors.len());
            let (mut n_instr, mut n_status) = (0, 0);
            for v in &vectors {
                let name = v["name"].as_str().unwrap();
                let bytes = hex(v["bytes_hex"].as_str().unwrap());
                match v["kind"].as_str().unwrap() {
                    "instruction" => {
                        for (i, built) in encode(v).iter().enumerate() {
                            assert_eq!(
                                built, &bytes,
                                "{name} (builder #{i}): rust {built:02x?} sdk {bytes:02x?}"
                            );
                        }
                        n_instr += 1;
                    }
                    "status" => {
                        check_status(v);
                        n_status += 1;
                    }
                    other => panic!("{name}: unknown kind {other}"),
                }
            }
            assert!(
                n_instr >= 12 && n_status >= 8,
                "{n_instr} instruction, {n_status} status"
            );
        }
    }
}
