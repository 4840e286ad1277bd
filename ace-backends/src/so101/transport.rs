//! Byte transports for the servo bus: the [`Transport`] trait and a real serial port on the
//! `serialport` crate.
//!
//! The bus ([`super::bus`]) only needs three blocking operations: write a packet, read what has
//! arrived within a deadline, and drop stale input before a new request. Keeping them behind a
//! trait lets tests drive the bus over a pseudo-terminal or an in-memory pipe.

use std::io::{self, Read, Write};
use std::time::Duration;

/// A blocking, half-duplex byte pipe to the servos.
pub trait Transport: Send {
    /// Writes every byte of `bytes` (one instruction packet).
    fn write_all(&mut self, bytes: &[u8]) -> io::Result<()>;

    /// Reads whatever has arrived into `buf`, waiting at most `timeout` for the first byte.
    ///
    /// Returns `Ok(0)` when nothing arrived in time. A closed or vanished port is an error,
    /// never `Ok(0)`.
    fn read_timeout(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize>;

    /// Drops unread input (late replies to an earlier, timed-out request).
    fn clear_input(&mut self) -> io::Result<()>;
}

/// A serial port (USB adapter, pty) opened with `serialport`, 8N1, no flow control.
pub struct SerialTransport {
    port: Box<dyn serialport::SerialPort>,
    name: String,
}

impl std::fmt::Debug for SerialTransport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SerialTransport")
            .field("port", &self.name)
            .finish()
    }
}

impl SerialTransport {
    /// Opens `path` at `baudrate` (exclusive on Unix). Fails if the port does not exist or is
    /// busy.
    pub fn open(path: &str, baudrate: u32) -> io::Result<Self> {
        let port = serialport::new(path, baudrate)
            .data_bits(serialport::DataBits::Eight)
            .parity(serialport::Parity::None)
            .stop_bits(serialport::StopBits::One)
            .flow_control(serialport::FlowControl::None)
            .timeout(Duration::from_millis(10))
            .open()
            .map_err(io::Error::from)?;
        Ok(SerialTransport {
            port,
            name: path.to_string(),
        })
    }

    /// The port's path.
    pub fn name(&self) -> &str {
        &self.name
    }
}

impl Transport for SerialTransport {
    fn write_all(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.port.write_all(bytes)?;
        self.port.flush()
    }

    fn read_timeout(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        // serialport stores the timeout and polls with it; setting it per call is cheap.
        self.port.set_timeout(timeout).map_err(io::Error::from)?;
        match self.port.read(buf) {
            Ok(0) => Err(io::Error::new(
                io::ErrorKind::BrokenPipe,
                "serial port closed (read returned end of file)",
            )),
            Ok(n) => Ok(n),
            Err(e) if e.kind() == io::ErrorKind::TimedOut => Ok(0),
            Err(e) => Err(e),
        }
    }

    fn clear_input(&mut self) -> io::Result<()> {
        self.port
            .clear(serialport::ClearBuffer::Input)
            .map_err(io::Error::from)
    }
}
