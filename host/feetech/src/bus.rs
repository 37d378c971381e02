//! Transactions on the bus: one instruction out, its status packets in, retried on a transient
//! fault.

use std::time::{Duration, Instant};

use crate::control_table::Register;
use crate::error::{BusError, ServoStatus};
use crate::packet::{self, BROADCAST_ID, Instruction, StatusPacket};
use crate::transport::Transport;

/// How long to wait and how often to try.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BusConfig {
    /// How long one status packet may take to arrive (a real bus answers in well under 1 ms).
    pub timeout: Duration,
    /// Tries of a transaction whose answer is lost or damaged before it fails (1 = no retry).
    pub attempts: u32,
}

impl Default for BusConfig {
    fn default() -> Self {
        BusConfig {
            timeout: Duration::from_millis(50),
            attempts: 3,
        }
    }
}

/// A Feetech bus over a [`Transport`].
pub struct Bus {
    transport: Box<dyn Transport>,
    config: BusConfig,
    /// Bytes received and not yet taken as a packet.
    rx: Vec<u8>,
}

impl std::fmt::Debug for Bus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Bus")
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

impl Bus {
    pub fn new(transport: impl Transport + 'static, config: BusConfig) -> Bus {
        Bus {
            transport: Box::new(transport),
            config,
            rx: Vec::new(),
        }
    }

    pub fn config(&self) -> BusConfig {
        self.config
    }

    /// Whether servo `id` answers.
    pub fn ping(&mut self, id: u8) -> Result<(), BusError> {
        self.transact(id, Instruction::Ping, &[], &[id]).map(|_| ())
    }

    /// `len` bytes from `address` of servo `id`.
    pub fn read_bytes(&mut self, id: u8, address: u8, len: u8) -> Result<Vec<u8>, BusError> {
        let mut answers = self.transact(id, Instruction::Read, &[address, len], &[id])?;
        Ok(answers.pop().map(|a| a.params).unwrap_or_default())
    }

    /// Register `register` of servo `id`.
    pub fn read(&mut self, id: u8, register: Register) -> Result<i32, BusError> {
        let bytes = self.read_bytes(id, register.address, register.size)?;
        register.decode(&bytes).ok_or(BusError::ShortRead {
            id,
            instruction: Instruction::Read,
            expected: register.size.into(),
            got: bytes.len(),
        })
    }

    /// Writes `bytes` from `address` of servo `id` and waits for its acknowledgement.
    pub fn write_bytes(&mut self, id: u8, address: u8, bytes: &[u8]) -> Result<(), BusError> {
        let mut params = vec![address];
        params.extend_from_slice(bytes);
        self.transact(id, Instruction::Write, &params, &[id])
            .map(|_| ())
    }

    /// Sets register `register` of servo `id` to `value`.
    pub fn write(&mut self, id: u8, register: Register, value: i32) -> Result<(), BusError> {
        let bytes = register.encode(value).ok_or(BusError::Value {
            id,
            register: register.name,
            value,
        })?;
        self.write_bytes(id, register.address, &bytes)
    }

    /// Register `register` of every servo in `ids`, in one SYNC READ (one answer each, in order).
    pub fn sync_read(&mut self, ids: &[u8], register: Register) -> Result<Vec<i32>, BusError> {
        let mut params = vec![register.address, register.size];
        params.extend_from_slice(ids);
        let answers = self.transact(BROADCAST_ID, Instruction::SyncRead, &params, ids)?;
        answers
            .iter()
            .map(|a| {
                register.decode(&a.params).ok_or(BusError::ShortRead {
                    id: a.id,
                    instruction: Instruction::SyncRead,
                    expected: register.size.into(),
                    got: a.params.len(),
                })
            })
            .collect()
    }

    /// Sets register `register` of each servo to its value, in one SYNC WRITE. No servo answers a
    /// sync write: it is sent once, and only a value that does not fit is refused (before
    /// anything is sent).
    pub fn sync_write(&mut self, register: Register, values: &[(u8, i32)]) -> Result<(), BusError> {
        let mut params = vec![register.address, register.size];
        for &(id, value) in values {
            let bytes = register.encode(value).ok_or(BusError::Value {
                id,
                register: register.name,
                value,
            })?;
            params.push(id);
            params.extend_from_slice(&bytes);
        }
        let packet = packet::instruction(BROADCAST_ID, Instruction::SyncWrite, &params)
            .map_err(BusError::Request)?;
        self.transport.send(&packet)?;
        Ok(())
    }

    /// Sends an instruction and takes one status packet from each of `answering`, retrying the
    /// whole exchange on a transient fault.
    fn transact(
        &mut self,
        id: u8,
        instruction: Instruction,
        params: &[u8],
        answering: &[u8],
    ) -> Result<Vec<StatusPacket>, BusError> {
        let packet = packet::instruction(id, instruction, params).map_err(BusError::Request)?;
        let attempts = self.config.attempts.max(1);
        let mut attempt = 0;
        loop {
            attempt += 1;
            match self.exchange(&packet, instruction, answering) {
                Ok(answers) => return Ok(answers),
                Err(e) if e.is_transient() && attempt < attempts => {
                    tracing_retry(&e, attempt);
                }
                Err(e) if e.is_transient() => {
                    return Err(BusError::GaveUp {
                        attempts,
                        last: Box::new(e),
                    });
                }
                Err(e) => return Err(e),
            }
        }
    }

    fn exchange(
        &mut self,
        packet: &[u8],
        instruction: Instruction,
        answering: &[u8],
    ) -> Result<Vec<StatusPacket>, BusError> {
        self.transport.clear_input()?;
        self.rx.clear();
        self.transport.send(packet)?;
        let mut answers = Vec::with_capacity(answering.len());
        for &id in answering {
            let answer = self.status(id, instruction)?;
            if answer.id != id {
                return Err(BusError::WrongId {
                    expected: id,
                    got: answer.id,
                    instruction,
                });
            }
            if answer.error != 0 {
                return Err(BusError::Servo {
                    id,
                    status: ServoStatus(answer.error),
                });
            }
            answers.push(answer);
        }
        Ok(answers)
    }

    /// The next status packet, waiting at most the configured timeout for it.
    fn status(&mut self, id: u8, instruction: Instruction) -> Result<StatusPacket, BusError> {
        let deadline = Instant::now() + self.config.timeout;
        let mut buf = [0u8; 256];
        loop {
            match packet::status_end(&self.rx) {
                Ok(Some((start, end))) => {
                    let decoded = packet::decode_status(&self.rx[start..end]);
                    self.rx.drain(..end);
                    return decoded.map_err(|error| BusError::Packet {
                        id,
                        instruction,
                        error,
                    });
                }
                Ok(None) => {}
                Err(error) => {
                    self.rx.clear();
                    return Err(BusError::Packet {
                        id,
                        instruction,
                        error,
                    });
                }
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(BusError::Timeout {
                    id,
                    instruction,
                    timeout_ms: self.config.timeout.as_millis() as u64,
                    got: self.rx.len(),
                });
            }
            let n = self.transport.receive(&mut buf, deadline - now)?;
            self.rx.extend_from_slice(&buf[..n]);
        }
    }
}

/// A retried fault is not an error of the caller's: it is noted on stderr only at debug level
/// (the crate has no logger; `HYMES_FEETECH_DEBUG=1` prints them).
fn tracing_retry(e: &BusError, attempt: u32) {
    if std::env::var_os("HYMES_FEETECH_DEBUG").is_some() {
        eprintln!("feetech: attempt {attempt} failed, retrying: {e}");
    }
}

#[cfg(test)]
mod tests {
    use std::collections::VecDeque;
    use std::sync::{Arc, Mutex};

    use super::*;
    use crate::control_table::{GOAL_POSITION, PRESENT_POSITION};
    use crate::packet::checksum;

    /// A scripted bus: each request is answered by the next scripted reply (bytes, possibly
    /// none or damaged); what was sent is kept.
    #[derive(Clone, Default)]
    struct Script {
        replies: Arc<Mutex<VecDeque<Vec<u8>>>>,
        sent: Arc<Mutex<Vec<Vec<u8>>>>,
        pending: Arc<Mutex<Vec<u8>>>,
    }

    impl Transport for Script {
        fn send(&mut self, bytes: &[u8]) -> std::io::Result<()> {
            self.sent.lock().unwrap().push(bytes.to_vec());
            if bytes[4] != Instruction::SyncWrite as u8
                && let Some(reply) = self.replies.lock().unwrap().pop_front()
            {
                self.pending.lock().unwrap().extend(reply);
            }
            Ok(())
        }
        fn receive(&mut self, buf: &mut [u8], _timeout: Duration) -> std::io::Result<usize> {
            let mut pending = self.pending.lock().unwrap();
            let n = pending.len().min(buf.len());
            buf[..n].copy_from_slice(&pending[..n]);
            pending.drain(..n);
            Ok(n)
        }
        fn clear_input(&mut self) -> std::io::Result<()> {
            self.pending.lock().unwrap().clear();
            Ok(())
        }
    }

    fn status(id: u8, error: u8, params: &[u8]) -> Vec<u8> {
        let mut body = vec![id, params.len() as u8 + 2, error];
        body.extend_from_slice(params);
        let chk = checksum(&body);
        let mut out = vec![0xFF, 0xFF];
        out.extend(body);
        out.push(chk);
        out
    }

    fn bus(replies: Vec<Vec<u8>>) -> (Bus, Script) {
        let script = Script::default();
        script.replies.lock().unwrap().extend(replies);
        let config = BusConfig {
            timeout: Duration::from_millis(5),
            attempts: 3,
        };
        (Bus::new(script.clone(), config), script)
    }

    #[test]
    fn a_read_decodes_the_answer() {
        let (mut bus, script) = bus(vec![status(2, 0, &[0x00, 0x08])]);
        assert_eq!(bus.read(2, PRESENT_POSITION).unwrap(), 2048);
        assert_eq!(
            script.sent.lock().unwrap()[0],
            packet::instruction(2, Instruction::Read, &[56, 2]).unwrap()
        );
    }

    #[test]
    fn a_damaged_answer_is_retried_then_given_up_with_its_cause() {
        let mut damaged = status(1, 0, &[0x00, 0x08]);
        *damaged.last_mut().unwrap() ^= 0x55;
        let (mut bus_ok, _) = bus(vec![damaged.clone(), status(1, 0, &[0x00, 0x08])]);
        assert_eq!(bus_ok.read(1, PRESENT_POSITION).unwrap(), 2048);
        let (mut bus_bad, script) = bus(vec![damaged.clone(), damaged.clone(), damaged]);
        let e = bus_bad.read(1, PRESENT_POSITION).unwrap_err();
        assert!(
            matches!(&e, BusError::GaveUp { attempts: 3, last }
                if matches!(**last, BusError::Packet { error: crate::PacketError::Checksum { .. }, .. })),
            "{e}"
        );
        assert_eq!(script.sent.lock().unwrap().len(), 3);
    }

    #[test]
    fn silence_is_a_timeout_naming_the_servo() {
        let (mut bus, _) = bus(vec![]);
        let e = bus.ping(7).unwrap_err();
        assert!(
            matches!(
                e.root(),
                BusError::Timeout {
                    id: 7,
                    instruction: Instruction::Ping,
                    ..
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn wrong_id_short_read_and_servo_errors_are_typed() {
        let (mut b, _) = bus(vec![status(3, 0, &[0, 8]); 3]);
        assert!(matches!(
            b.read(2, PRESENT_POSITION).unwrap_err().root(),
            BusError::WrongId {
                expected: 2,
                got: 3,
                ..
            }
        ));
        let (mut b, _) = bus(vec![status(2, 0, &[8]); 3]);
        assert!(matches!(
            b.read(2, PRESENT_POSITION).unwrap_err().root(),
            BusError::ShortRead {
                expected: 2,
                got: 1,
                ..
            }
        ));
        let (mut b, script) = bus(vec![status(2, 0x24, &[])]);
        let e = b.write(2, GOAL_POSITION, 100).unwrap_err();
        assert!(
            matches!(
                e,
                BusError::Servo {
                    id: 2,
                    status: ServoStatus(0x24)
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("overheating, checksum"), "{e}");
        assert_eq!(script.sent.lock().unwrap().len(), 1, "not retried");
        let e = b.write(2, GOAL_POSITION, 1 << 16).unwrap_err();
        assert!(matches!(e, BusError::Value { .. }), "{e}");
    }

    #[test]
    fn sync_read_takes_one_answer_per_id_and_sync_write_packs_them() {
        let mut answers = status(1, 0, &[0xB8, 0x0B]);
        answers.extend(status(2, 0, &[0x00, 0x08]));
        let (mut b, script) = bus(vec![answers]);
        assert_eq!(
            b.sync_read(&[1, 2], PRESENT_POSITION).unwrap(),
            [3000, 2048]
        );
        b.sync_write(GOAL_POSITION, &[(1, 100), (2, 4095)]).unwrap();
        let sent = script.sent.lock().unwrap();
        assert_eq!(
            sent[0],
            packet::instruction(0xFE, Instruction::SyncRead, &[56, 2, 1, 2]).unwrap()
        );
        assert_eq!(
            sent[1],
            packet::instruction(
                0xFE,
                Instruction::SyncWrite,
                &[42, 2, 1, 100, 0, 2, 0xFF, 0x0F]
            )
            .unwrap()
        );
    }

    #[test]
    fn noise_before_an_answer_is_skipped_and_a_bad_length_is_a_packet_error() {
        let mut noisy = vec![0x00, 0x42, 0xFF];
        noisy.extend(status(1, 0, &[]));
        let (mut b, _) = bus(vec![noisy]);
        b.ping(1).unwrap();
        let (mut b, _) = bus(vec![vec![0xFF, 0xFF, 1, 0, 0, 0]; 3]);
        assert!(matches!(
            b.ping(1).unwrap_err().root(),
            BusError::Packet {
                error: crate::PacketError::BadLength { len: 0 },
                ..
            }
        ));
    }
}
