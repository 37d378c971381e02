//! What carries the bytes: a serial port, or anything else that reads with a timeout.

use std::io::{Read, Write};
use std::time::Duration;

use crate::error::BusError;

/// A byte pipe to the bus.
pub trait Transport: Send {
    /// Send all of `bytes`.
    fn send(&mut self, bytes: &[u8]) -> std::io::Result<()>;
    /// Read what has arrived into `buf`, waiting at most `timeout` for the first byte; Ok(0) when
    /// nothing came in time.
    fn receive(&mut self, buf: &mut [u8], timeout: Duration) -> std::io::Result<usize>;
    /// Drop whatever waits to be read (a late answer to an earlier, abandoned request).
    fn clear_input(&mut self) -> std::io::Result<()>;
}

/// A serial port (a USB adapter such as the SO-101's Waveshare board, or a pseudo-terminal).
pub struct SerialTransport {
    port: Box<dyn serialport::SerialPort>,
}

impl std::fmt::Debug for SerialTransport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SerialTransport")
            .field("port", &self.port.name())
            .finish()
    }
}

/// Opens `path` at `baud` (1,000,000 for an SO-101), 8N1, no flow control.
pub fn open_serial(path: &str, baud: u32) -> Result<SerialTransport, BusError> {
    let port = serialport::new(path, baud)
        .timeout(Duration::from_millis(20))
        .open()
        .map_err(|e| BusError::Open {
            port: path.to_string(),
            message: e.to_string(),
        })?;
    Ok(SerialTransport { port })
}

impl Transport for SerialTransport {
    fn send(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        self.port.write_all(bytes)?;
        self.port.flush()
    }

    fn receive(&mut self, buf: &mut [u8], timeout: Duration) -> std::io::Result<usize> {
        self.port
            .set_timeout(timeout.max(Duration::from_millis(1)))
            .map_err(std::io::Error::other)?;
        match self.port.read(buf) {
            Ok(n) => Ok(n),
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => Ok(0),
            Err(e) => Err(e),
        }
    }

    fn clear_input(&mut self) -> std::io::Result<()> {
        self.port
            .clear(serialport::ClearBuffer::Input)
            .map_err(std::io::Error::other)
    }
}
