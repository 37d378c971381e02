//! msgpack messages in openpi's numpy convention (VELOCITY_PROTOCOL.md, "Transport").
//!
//! A message is a msgpack map with str keys; an array inside it is a map
//! `{b"__ndarray__": true, b"data": <bin>, b"dtype": "<f4", b"shape": [..]}` with **bin** keys
//! (what openpi-client's `msgpack_numpy` writes and reads). Only `<f4`, `<f8`, `<i8`, `|u1` and `|b1`
//! are read; anything else is refused, and nothing is ever unpickled.

use rmpv::Value;

/// Why a message or an array in it could not be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CodecError {
    #[error("not msgpack: {0}")]
    Msgpack(String),
    #[error("not a map")]
    NotMap,
    #[error("`{0}` is missing")]
    Missing(String),
    #[error("`{key}`: {reason}")]
    Invalid { key: String, reason: String },
}

/// The element types the protocol carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dtype {
    F32,
    /// float64: what openpi's clients send their state as (numpy's default float).
    F64,
    I64,
    U8,
    Bool,
}

impl Dtype {
    pub fn name(self) -> &'static str {
        match self {
            Dtype::F32 => "<f4",
            Dtype::F64 => "<f8",
            Dtype::I64 => "<i8",
            Dtype::U8 => "|u1",
            Dtype::Bool => "|b1",
        }
    }

    fn size(self) -> usize {
        match self {
            Dtype::F32 => 4,
            Dtype::F64 | Dtype::I64 => 8,
            Dtype::U8 | Dtype::Bool => 1,
        }
    }

    fn parse(s: &str) -> Option<Self> {
        // numpy writes "<f4" on little-endian machines; "=" and "|" mean native / no order.
        match s {
            "<f4" | "=f4" | "float32" => Some(Dtype::F32),
            "<f8" | "=f8" | "float64" => Some(Dtype::F64),
            "<i8" | "=i8" | "int64" => Some(Dtype::I64),
            "|u1" | "<u1" | "uint8" => Some(Dtype::U8),
            "|b1" | "<b1" | "bool" => Some(Dtype::Bool),
            _ => None,
        }
    }
}

/// An array as it travels: element type, shape and raw little-endian bytes.
#[derive(Debug, Clone, PartialEq)]
pub struct Array {
    pub dtype: Dtype,
    pub shape: Vec<usize>,
    pub data: Vec<u8>,
}

impl Array {
    pub fn f32(shape: Vec<usize>, values: &[f32]) -> Self {
        Self {
            dtype: Dtype::F32,
            shape,
            data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        }
    }

    pub fn i64(shape: Vec<usize>, values: &[i64]) -> Self {
        Self {
            dtype: Dtype::I64,
            shape,
            data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        }
    }

    pub fn u8(shape: Vec<usize>, values: Vec<u8>) -> Self {
        Self {
            dtype: Dtype::U8,
            shape,
            data: values,
        }
    }

    /// The numbers of an `<f4` array.
    pub fn to_f32(&self) -> Option<Vec<f32>> {
        (self.dtype == Dtype::F32).then(|| {
            self.data
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect()
        })
    }

    /// The numbers of a float array (`<f4` or `<f8`), as f64.
    pub fn to_f64(&self) -> Option<Vec<f64>> {
        match self.dtype {
            Dtype::F32 => self
                .to_f32()
                .map(|v| v.into_iter().map(f64::from).collect()),
            Dtype::F64 => Some(
                self.data
                    .chunks_exact(8)
                    .map(|b| f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]))
                    .collect(),
            ),
            _ => None,
        }
    }

    /// The msgpack-numpy map.
    pub fn to_value(&self) -> Value {
        Value::Map(vec![
            (Value::Binary(b"__ndarray__".to_vec()), Value::Boolean(true)),
            (
                Value::Binary(b"data".to_vec()),
                Value::Binary(self.data.clone()),
            ),
            (
                Value::Binary(b"dtype".to_vec()),
                Value::from(self.dtype.name()),
            ),
            (
                Value::Binary(b"shape".to_vec()),
                Value::Array(self.shape.iter().map(|&d| Value::from(d as u64)).collect()),
            ),
        ])
    }

    /// Reads a msgpack-numpy map; `key` names it in errors.
    pub fn from_value(value: &Value, key: &str) -> Result<Self, CodecError> {
        let bad = |reason: &str| CodecError::Invalid {
            key: key.to_string(),
            reason: reason.to_string(),
        };
        let Value::Map(pairs) = value else {
            return Err(bad("not an array (a msgpack-numpy map)"));
        };
        let field = |name: &[u8]| {
            pairs.iter().find_map(|(k, v)| match k {
                // bin keys, as openpi writes them; str keys are read too.
                Value::Binary(b) if b == name => Some(v),
                Value::String(s) if s.as_bytes() == name => Some(v),
                _ => None,
            })
        };
        if field(b"__ndarray__").and_then(Value::as_bool) != Some(true) {
            return Err(bad("not an array (no __ndarray__ marker)"));
        }
        let dtype_name = field(b"dtype")
            .and_then(Value::as_str)
            .ok_or_else(|| bad("dtype is not a string"))?;
        let dtype = Dtype::parse(dtype_name).ok_or_else(|| {
            bad(&format!(
                "dtype {dtype_name:?} is refused (only <f4, <f8, <i8, |u1, |b1)"
            ))
        })?;
        let shape: Vec<usize> = match field(b"shape") {
            Some(Value::Array(dims)) => dims
                .iter()
                .map(|d| d.as_u64().map(|d| d as usize))
                .collect::<Option<_>>()
                .ok_or_else(|| bad("shape holds a non-integer"))?,
            _ => return Err(bad("shape is not an array")),
        };
        let data = match field(b"data") {
            Some(Value::Binary(b)) => b.clone(),
            _ => return Err(bad("data is not bin")),
        };
        let count = shape
            .iter()
            .try_fold(1usize, |n, &d| n.checked_mul(d))
            .ok_or_else(|| bad("shape overflows"))?;
        if count.checked_mul(dtype.size()) != Some(data.len()) {
            return Err(bad(&format!(
                "shape {shape:?} of {} needs {} bytes, data has {}",
                dtype.name(),
                count.saturating_mul(dtype.size()),
                data.len()
            )));
        }
        Ok(Self { dtype, shape, data })
    }
}

/// A message map from (str key, value) pairs.
pub fn message(pairs: Vec<(&str, Value)>) -> Value {
    Value::Map(
        pairs
            .into_iter()
            .map(|(k, v)| (Value::from(k), v))
            .collect(),
    )
}

/// msgpack bytes of a value.
pub fn to_bytes(value: &Value) -> Vec<u8> {
    let mut out = Vec::new();
    // Writing into a Vec cannot fail.
    let _ = rmpv::encode::write_value(&mut out, value);
    out
}

/// The most values one message may hold (every map key, map value, array element and scalar
/// counts one; a string or a binary is one value whatever its length): openpi's requests hold
/// dozens, a velocity reply a handful. Decoded, a value costs some 40 bytes besides its payload,
/// so a message's memory is at most about 2.6 MB plus its own bytes, however it is made.
pub const MAX_VALUES: usize = 1 << 16;
/// The deepest nesting of maps and arrays one message may have.
pub const MAX_DEPTH: usize = 64;

/// Walks msgpack `bytes` without building anything: Ok when they are one complete value of at
/// most `max_values` values nested at most `max_depth` deep, with nothing after it.
pub fn check_budget(bytes: &[u8], max_values: usize, max_depth: usize) -> Result<(), CodecError> {
    let bad = |reason: String| CodecError::Msgpack(reason);
    let mut at = 0usize;
    // Children still to read at each open level.
    let mut open: Vec<u64> = Vec::new();
    let mut values = 0usize;
    let take = |at: &mut usize, n: usize| -> Result<&[u8], CodecError> {
        let end = at
            .checked_add(n)
            .filter(|e| *e <= bytes.len())
            .ok_or_else(|| bad(format!("truncated at byte {at}")))?;
        let out = &bytes[*at..end];
        *at = end;
        Ok(out)
    };
    let length = |at: &mut usize, width: usize| -> Result<u64, CodecError> {
        let raw = take(at, width)?;
        Ok(raw.iter().fold(0u64, |acc, b| (acc << 8) | u64::from(*b)))
    };
    loop {
        values += 1;
        if values > max_values {
            return Err(bad(format!("more than {max_values} values in one message")));
        }
        let marker = take(&mut at, 1)?[0];
        // (children of a container, bytes of payload to skip)
        let (children, skip): (u64, u64) = match marker {
            0x00..=0x7f | 0xe0..=0xff | 0xc0 | 0xc2 | 0xc3 => (0, 0),
            0x80..=0x8f => (2 * u64::from(marker & 0x0f), 0),
            0x90..=0x9f => (u64::from(marker & 0x0f), 0),
            0xa0..=0xbf => (0, u64::from(marker & 0x1f)),
            0xc4 | 0xd9 => (0, length(&mut at, 1)?),
            0xc5 | 0xda => (0, length(&mut at, 2)?),
            0xc6 | 0xdb => (0, length(&mut at, 4)?),
            0xc7 => (0, length(&mut at, 1)? + 1),
            0xc8 => (0, length(&mut at, 2)? + 1),
            0xc9 => (0, length(&mut at, 4)? + 1),
            0xca => (0, 4),
            0xcb => (0, 8),
            0xcc | 0xd0 => (0, 1),
            0xcd | 0xd1 => (0, 2),
            0xce | 0xd2 => (0, 4),
            0xcf | 0xd3 => (0, 8),
            0xd4 => (0, 2),
            0xd5 => (0, 3),
            0xd6 => (0, 5),
            0xd7 => (0, 9),
            0xd8 => (0, 17),
            0xdc => (length(&mut at, 2)?, 0),
            0xdd => (length(&mut at, 4)?, 0),
            0xde => (2 * length(&mut at, 2)?, 0),
            0xdf => (2 * length(&mut at, 4)?, 0),
            0xc1 => return Err(bad(format!("byte {} is the reserved marker 0xc1", at - 1))),
        };
        take(&mut at, usize::try_from(skip).unwrap_or(usize::MAX))?;
        if matches!(marker, 0x80..=0x9f | 0xdc..=0xdf) {
            // A container: its children come next (an empty one is a leaf).
            if children > 0 {
                if open.len() >= max_depth {
                    return Err(bad(format!("nested deeper than {max_depth}")));
                }
                // More children than bytes left is a lie the walk would find anyway; say so now.
                if children > (bytes.len() - at) as u64 {
                    return Err(bad(format!(
                        "a container of {children} entries in {} bytes",
                        bytes.len() - at
                    )));
                }
                open.push(children);
                continue;
            }
        }
        // A leaf ended: close every level it completes.
        loop {
            match open.last_mut() {
                None => {
                    return if at == bytes.len() {
                        Ok(())
                    } else {
                        Err(bad(format!("{} bytes after the message", bytes.len() - at)))
                    };
                }
                Some(left) => {
                    *left -= 1;
                    if *left > 0 {
                        break;
                    }
                    open.pop();
                }
            }
        }
    }
}

/// The value of msgpack bytes, which must be one map and nothing after it, within
/// [`MAX_VALUES`] values and [`MAX_DEPTH`] levels (checked before anything is built).
pub fn from_bytes(bytes: &[u8]) -> Result<Value, CodecError> {
    check_budget(bytes, MAX_VALUES, MAX_DEPTH)?;
    let mut cursor = bytes;
    // Bounded nesting: a hostile peer cannot exhaust the stack with deep arrays.
    let value = rmpv::decode::read_value_with_max_depth(&mut cursor, MAX_DEPTH + 1)
        .map_err(|e| CodecError::Msgpack(e.to_string()))?;
    if !cursor.is_empty() {
        return Err(CodecError::Msgpack(format!(
            "{} bytes after the message",
            cursor.len()
        )));
    }
    if !matches!(value, Value::Map(_)) {
        return Err(CodecError::NotMap);
    }
    Ok(value)
}

/// A map's value under the str key `key`.
pub fn get<'v>(map: &'v Value, key: &str) -> Option<&'v Value> {
    match map {
        Value::Map(pairs) => pairs.iter().find_map(|(k, v)| match k {
            Value::String(s) if s.as_str() == Some(key) => Some(v),
            Value::Binary(b) if b == key.as_bytes() => Some(v),
            _ => None,
        }),
        _ => None,
    }
}

/// The str under `key`.
pub fn get_str<'v>(map: &'v Value, key: &str) -> Result<&'v str, CodecError> {
    let v = get(map, key).ok_or_else(|| CodecError::Missing(key.into()))?;
    v.as_str().ok_or_else(|| CodecError::Invalid {
        key: key.into(),
        reason: "not a string".into(),
    })
}

/// The non-negative integer under `key`.
pub fn get_u64(map: &Value, key: &str) -> Result<u64, CodecError> {
    let v = get(map, key).ok_or_else(|| CodecError::Missing(key.into()))?;
    v.as_u64().ok_or_else(|| CodecError::Invalid {
        key: key.into(),
        reason: "not a non-negative integer".into(),
    })
}

/// The array under `key`.
pub fn get_array(map: &Value, key: &str) -> Result<Array, CodecError> {
    let v = get(map, key).ok_or_else(|| CodecError::Missing(key.into()))?;
    Array::from_value(v, key)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every kind of value msgpack has, nested.
    fn every_kind() -> Value {
        message(vec![
            ("nil", Value::Nil),
            (
                "bools",
                Value::Array(vec![Value::from(true), Value::from(false)]),
            ),
            (
                "ints",
                Value::Array(
                    [
                        0i64,
                        1,
                        127,
                        128,
                        255,
                        256,
                        65535,
                        65536,
                        1 << 33,
                        -1,
                        -32,
                        -33,
                        -129,
                        -40000,
                        i64::MIN,
                    ]
                    .into_iter()
                    .map(Value::from)
                    .collect(),
                ),
            ),
            ("u64", Value::from(u64::MAX)),
            ("f32", Value::F32(1.5)),
            ("f64", Value::F64(-2.25)),
            ("str", Value::from("x".repeat(40))),
            ("long str", Value::from("y".repeat(70_000))),
            ("bin", Value::Binary(vec![7; 300])),
            ("ext", Value::Ext(3, vec![1, 2, 3, 4])),
            ("fixext", Value::Ext(1, vec![9; 16])),
            ("empty", Value::Array(vec![])),
            ("empty map", Value::Map(vec![])),
            (
                "array",
                Array::f32(vec![2, 2], &[1.0, 2.0, 3.0, 4.0]).to_value(),
            ),
            (
                "deep",
                (0..20).fold(Value::from(1), |v, _| Value::Array(vec![v, Value::Nil])),
            ),
        ])
    }

    #[test]
    fn the_budget_walk_reads_what_rmpv_writes() {
        let bytes = to_bytes(&every_kind());
        check_budget(&bytes, MAX_VALUES, MAX_DEPTH).expect("a whole message");
        assert_eq!(from_bytes(&bytes).unwrap(), every_kind());
        // Cut anywhere, it is not whole; with a byte after it, not one message.
        for cut in (0..bytes.len()).step_by(97).chain([bytes.len() - 1]) {
            assert!(
                check_budget(&bytes[..cut], MAX_VALUES, MAX_DEPTH).is_err(),
                "cut at {cut}"
            );
        }
        let mut longer = bytes.clone();
        longer.push(0xc0);
        let e = check_budget(&longer, MAX_VALUES, MAX_DEPTH).unwrap_err();
        assert!(e.to_string().contains("1 bytes after the message"), "{e}");
        let e = check_budget(&[0x91, 0xc1], MAX_VALUES, MAX_DEPTH).unwrap_err();
        assert!(e.to_string().contains("reserved marker"), "{e}");
    }

    #[test]
    fn an_amplifying_message_is_refused_before_anything_is_built() {
        // A map of 8 million `"" -> nil` entries: 16 MiB that rmpv would build into some 1.3 GB.
        let n: u32 = 8_000_000;
        let mut bytes = vec![0xdf];
        bytes.extend_from_slice(&n.to_be_bytes());
        for _ in 0..n {
            bytes.extend_from_slice(&[0xa0, 0xc0]);
        }
        let started = std::time::Instant::now();
        let e = from_bytes(&bytes).unwrap_err();
        assert!(e.to_string().contains("more than 65536 values"), "{e}");
        // A container claiming more entries than bytes remain is refused at once.
        let e = from_bytes(&[0xdf, 0xff, 0xff, 0xff, 0xff, 0xa0]).unwrap_err();
        assert!(e.to_string().contains("entries in 1 bytes"), "{e}");
        // Nesting past the bound.
        let mut deep = vec![0x91; MAX_DEPTH + 1];
        deep.push(0xc0);
        let e = from_bytes(&deep).unwrap_err();
        assert!(e.to_string().contains("nested deeper than 64"), "{e}");
        eprintln!("refused in {:?}", started.elapsed());
    }

    #[test]
    fn arrays_round_trip_with_bin_keys() {
        let a = Array::f32(vec![2, 3], &[1.0, -2.5, 3.0, 0.0, 1e-7, 7.0]);
        let v = a.to_value();
        // The keys are bin, as openpi's msgpack_numpy writes them.
        let Value::Map(pairs) = &v else {
            panic!("not a map")
        };
        assert!(pairs.iter().all(|(k, _)| matches!(k, Value::Binary(_))));
        let back = Array::from_value(&v, "x").expect("reads back");
        assert_eq!(back, a);
        assert_eq!(
            back.to_f32().expect("f32"),
            vec![1.0, -2.5, 3.0, 0.0, 1e-7, 7.0]
        );
    }

    #[test]
    fn refused_dtypes_and_bad_sizes_are_named() {
        let mut v = Array::f32(vec![1], &[1.0]).to_value();
        if let Value::Map(pairs) = &mut v {
            pairs[2].1 = Value::from("|O");
        }
        let e = Array::from_value(&v, "x").expect_err("object dtype refused");
        assert!(e.to_string().contains("\"|O\" is refused"), "{e}");
        let short = Array {
            dtype: Dtype::F32,
            shape: vec![3],
            data: vec![0; 8],
        };
        let e = Array::from_value(&short.to_value(), "v").expect_err("short data");
        assert!(e.to_string().contains("needs 12 bytes, data has 8"), "{e}");
        let huge = Array {
            dtype: Dtype::F32,
            shape: vec![usize::MAX, 4],
            data: vec![],
        };
        let e = Array::from_value(&huge.to_value(), "v").expect_err("overflow");
        assert!(e.to_string().contains("overflows"), "{e}");
    }

    #[test]
    fn messages_must_be_one_map() {
        assert_eq!(
            from_bytes(&to_bytes(&Value::from(3))),
            Err(CodecError::NotMap)
        );
        let mut bytes = to_bytes(&message(vec![("type", Value::from("x"))]));
        bytes.push(0);
        assert!(
            from_bytes(&bytes)
                .expect_err("trailing")
                .to_string()
                .contains("after")
        );
        assert!(matches!(
            from_bytes(&[0x82, 0xa4]),
            Err(CodecError::Msgpack(_))
        ));
        let ok =
            from_bytes(&to_bytes(&message(vec![("type", Value::from("x"))]))).expect("a map reads");
        assert_eq!(get_str(&ok, "type"), Ok("x"));
        assert_eq!(get_u64(&ok, "seq"), Err(CodecError::Missing("seq".into())));
    }
}
