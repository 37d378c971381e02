//! Instruction and status packets (see the crate docs for the layout), checksums and
//! sign-magnitude values.

use crate::error::PacketError;

/// The id every servo listens to (no servo answers it, except a sync read's addressees).
pub const BROADCAST_ID: u8 = 0xFE;
/// The largest id a servo can have.
pub const MAX_ID: u8 = 0xFC;

/// An instruction the driver sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Instruction {
    Ping = 0x01,
    Read = 0x02,
    Write = 0x03,
    SyncRead = 0x82,
    SyncWrite = 0x83,
}

impl std::fmt::Display for Instruction {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Instruction::Ping => "PING",
            Instruction::Read => "READ",
            Instruction::Write => "WRITE",
            Instruction::SyncRead => "SYNC READ",
            Instruction::SyncWrite => "SYNC WRITE",
        })
    }
}

/// The checksum of a packet's body (ID through the last parameter): the bitwise not of the byte
/// sum, modulo 256.
pub fn checksum(body: &[u8]) -> u8 {
    !body.iter().fold(0u8, |sum, b| sum.wrapping_add(*b))
}

/// The instruction packet `FF FF id len inst params.. chk`. Refused when the parameters do not
/// fit one packet (253 bytes at most).
pub fn instruction(id: u8, inst: Instruction, params: &[u8]) -> Result<Vec<u8>, PacketError> {
    // LEN is one byte: 253 parameters at most.
    let len = u8::try_from(params.len() + 2).map_err(|_| PacketError::TooLong {
        params: params.len(),
    })?;
    let mut packet = Vec::with_capacity(params.len() + 6);
    packet.extend_from_slice(&[0xFF, 0xFF, id, len, inst as u8]);
    packet.extend_from_slice(params);
    let chk = checksum(&packet[2..]);
    packet.push(chk);
    Ok(packet)
}

/// A servo's answer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StatusPacket {
    pub id: u8,
    /// The servo's error bits (0 when all is well; see [`ServoStatus`](crate::ServoStatus)).
    pub error: u8,
    pub params: Vec<u8>,
}

/// Where the first whole status packet in `bytes` ends, or None when more bytes are needed.
/// Bytes before a header (line noise, a stale answer's tail) are skipped; a header whose LEN
/// cannot be a status packet is an error.
pub fn status_end(bytes: &[u8]) -> Result<Option<(usize, usize)>, PacketError> {
    let Some(start) = bytes.windows(2).position(|w| w == [0xFF, 0xFF]) else {
        return Ok(None);
    };
    // FF FF FF ..: the header is the last two of the run.
    let mut start = start;
    while bytes.get(start + 2) == Some(&0xFF) {
        start += 1;
    }
    let Some(&len) = bytes.get(start + 3) else {
        return Ok(None);
    };
    if len < 2 {
        return Err(PacketError::BadLength { len });
    }
    let end = start + 4 + usize::from(len);
    Ok((end <= bytes.len()).then_some((start, end)))
}

/// Decodes one whole status packet `FF FF id len error params.. chk`.
pub fn decode_status(packet: &[u8]) -> Result<StatusPacket, PacketError> {
    if packet.len() < 6 {
        return Err(PacketError::Short { len: packet.len() });
    }
    if packet[..2] != [0xFF, 0xFF] {
        return Err(PacketError::NoHeader);
    }
    let len = packet[3];
    if len < 2 || usize::from(len) + 4 != packet.len() {
        return Err(PacketError::BadLength { len });
    }
    let (body, chk) = packet[2..].split_at(packet.len() - 3);
    let expected = checksum(body);
    if chk[0] != expected {
        return Err(PacketError::Checksum {
            expected,
            got: chk[0],
        });
    }
    Ok(StatusPacket {
        id: packet[2],
        error: packet[4],
        params: packet[5..packet.len() - 1].to_vec(),
    })
}

/// `value` as sign-magnitude with the sign in bit `sign_bit`; None when its magnitude does not
/// fit below that bit.
pub fn to_sign_magnitude(value: i32, sign_bit: u8) -> Option<u16> {
    let limit = 1u32 << sign_bit;
    let magnitude = value.unsigned_abs();
    if sign_bit > 15 || magnitude >= limit {
        return None;
    }
    let raw = if value < 0 {
        magnitude | limit
    } else {
        magnitude
    };
    u16::try_from(raw).ok()
}

/// The value of sign-magnitude `raw` with the sign in bit `sign_bit` (bits above it ignored).
pub fn from_sign_magnitude(raw: u16, sign_bit: u8) -> i32 {
    let bit = u32::from(sign_bit.min(15));
    let magnitude = i32::from(raw) & ((1 << bit) - 1);
    if u32::from(raw) & (1 << bit) != 0 {
        -magnitude
    } else {
        magnitude
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ping_is_encoded_as_the_manual_shows() {
        // The STS manual's example: ping id 1 is FF FF 01 02 01 FB.
        assert_eq!(
            instruction(1, Instruction::Ping, &[]).unwrap(),
            [0xFF, 0xFF, 0x01, 0x02, 0x01, 0xFB]
        );
        // Read two bytes at 56 from id 1.
        let read = instruction(1, Instruction::Read, &[56, 2]).unwrap();
        assert_eq!(read, [0xFF, 0xFF, 1, 4, 2, 56, 2, !(1u8 + 4 + 2 + 56 + 2)]);
    }

    #[test]
    fn a_status_packet_decodes_and_a_damaged_one_is_refused_by_kind() {
        let mut body = vec![3u8, 4, 0, 0xB8, 0x0B];
        body.push(checksum(&body));
        let mut packet = vec![0xFF, 0xFF];
        packet.extend_from_slice(&body);
        assert_eq!(
            decode_status(&packet).unwrap(),
            StatusPacket {
                id: 3,
                error: 0,
                params: vec![0xB8, 0x0B]
            }
        );
        let mut bad = packet.clone();
        *bad.last_mut().unwrap() ^= 0xFF;
        assert!(matches!(
            decode_status(&bad),
            Err(PacketError::Checksum { .. })
        ));
        assert_eq!(
            decode_status(&packet[..4]),
            Err(PacketError::Short { len: 4 })
        );
        let mut no_header = packet.clone();
        no_header[0] = 0;
        assert_eq!(decode_status(&no_header), Err(PacketError::NoHeader));
        let mut wrong_len = packet.clone();
        wrong_len[3] = 9;
        assert_eq!(
            decode_status(&wrong_len),
            Err(PacketError::BadLength { len: 9 })
        );
        wrong_len[3] = 1;
        assert_eq!(
            decode_status(&wrong_len),
            Err(PacketError::BadLength { len: 1 })
        );
    }

    #[test]
    fn a_status_packet_is_found_after_noise_and_waits_for_its_tail() {
        let mut body = vec![1u8, 2, 0];
        body.push(checksum(&body));
        let mut stream = vec![0x00, 0x13, 0xFF, 0xFF, 0xFF];
        stream.extend_from_slice(&body);
        assert_eq!(status_end(&stream), Ok(Some((3, stream.len()))));
        assert_eq!(status_end(&stream[..stream.len() - 1]), Ok(None));
        assert_eq!(status_end(&[0x00, 0xFF]), Ok(None));
        assert_eq!(
            status_end(&[0xFF, 0xFF, 1, 0]),
            Err(PacketError::BadLength { len: 0 })
        );
    }

    #[test]
    fn oversized_parameters_are_refused_not_truncated() {
        assert_eq!(
            instruction(1, Instruction::Write, &[0; 254]),
            Err(PacketError::TooLong { params: 254 })
        );
        assert!(instruction(1, Instruction::Write, &[0; 253]).is_ok());
    }

    #[test]
    fn sign_magnitude_round_trips_within_its_bits() {
        for bit in [10u8, 11, 15] {
            let max = (1i32 << bit) - 1;
            for v in [0, 1, -1, max, -max, 904, -904] {
                if v.abs() <= max {
                    let raw = to_sign_magnitude(v, bit).unwrap();
                    assert_eq!(from_sign_magnitude(raw, bit), v, "{v} in bit {bit}");
                }
            }
            assert_eq!(to_sign_magnitude(max + 1, bit), None);
        }
        assert_eq!(to_sign_magnitude(-904, 11), Some(0x0B88));
        assert_eq!(to_sign_magnitude(1, 16), None);
    }
}
