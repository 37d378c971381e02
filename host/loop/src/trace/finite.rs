//! NaN and infinities through JSON at any depth.
//!
//! JSON has no NaN or infinity, and serde_json writes them as `null`, which then fails to read back
//! as a number: a trace holding a sensor's NaN deep inside an observation (or a program's NaN
//! inside a constraint) would be unreadable. These adapters wrap serde_json's serializer and
//! deserializer for a whole message: every f64 or f32 is written as [`F64`] writes it (the strings
//! `NaN`, `inf`, `-inf` when not finite), and wherever the type being read asks for a float, those
//! strings read back as the number. The conversion is directed by the type: a string field whose
//! text is "NaN" stays a string.
//!
//! Everything else is forwarded unchanged; each adapter re-wraps what it hands on (elements,
//! fields, map entries, variants, options), so the rule holds at every depth.

use std::fmt;

use serde::de::{self, DeserializeSeed, Deserializer, Visitor};
use serde::ser::{self, Serialize, Serializer};

use super::schema::F64;

/// Serialises `T` with non-finite numbers kept, at any depth.
pub(super) struct Finite<'a, T: ?Sized>(pub(super) &'a T);

impl<T: Serialize + ?Sized> Serialize for Finite<'_, T> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.0.serialize(Ser(s))
    }
}

/// Reads a `T` from JSON written through [`Finite`] (or by serde_json directly).
pub(super) fn from_slice<T: de::DeserializeOwned>(data: &[u8]) -> serde_json::Result<T> {
    let mut de = serde_json::Deserializer::from_slice(data);
    let value = T::deserialize(De(&mut de))?;
    de.end()?;
    Ok(value)
}

/// A serializer (or one of its compound states) whose values go through [`Finite`].
struct Ser<S>(S);

/// Forwards serializer methods that carry no nested value.
macro_rules! forward_ser {
    ($($method:ident($($arg:ident: $ty:ty),*);)*) => {
        $(fn $method(self, $($arg: $ty),*) -> Result<S::Ok, S::Error> {
            self.0.$method($($arg),*)
        })*
    };
}

impl<S: Serializer> Serializer for Ser<S> {
    type Ok = S::Ok;
    type Error = S::Error;
    type SerializeSeq = Ser<S::SerializeSeq>;
    type SerializeTuple = Ser<S::SerializeTuple>;
    type SerializeTupleStruct = Ser<S::SerializeTupleStruct>;
    type SerializeTupleVariant = Ser<S::SerializeTupleVariant>;
    type SerializeMap = Ser<S::SerializeMap>;
    type SerializeStruct = Ser<S::SerializeStruct>;
    type SerializeStructVariant = Ser<S::SerializeStructVariant>;

    fn serialize_f64(self, v: f64) -> Result<S::Ok, S::Error> {
        F64(v).serialize(self.0)
    }

    fn serialize_f32(self, v: f32) -> Result<S::Ok, S::Error> {
        if v.is_finite() {
            self.0.serialize_f32(v)
        } else {
            F64(f64::from(v)).serialize(self.0)
        }
    }

    forward_ser! {
        serialize_bool(v: bool);
        serialize_i8(v: i8);
        serialize_i16(v: i16);
        serialize_i32(v: i32);
        serialize_i64(v: i64);
        serialize_i128(v: i128);
        serialize_u8(v: u8);
        serialize_u16(v: u16);
        serialize_u32(v: u32);
        serialize_u64(v: u64);
        serialize_u128(v: u128);
        serialize_char(v: char);
        serialize_str(v: &str);
        serialize_bytes(v: &[u8]);
        serialize_none();
        serialize_unit();
        serialize_unit_struct(name: &'static str);
        serialize_unit_variant(name: &'static str, index: u32, variant: &'static str);
    }

    fn serialize_some<T: Serialize + ?Sized>(self, v: &T) -> Result<S::Ok, S::Error> {
        self.0.serialize_some(&Finite(v))
    }

    fn serialize_newtype_struct<T: Serialize + ?Sized>(
        self,
        name: &'static str,
        v: &T,
    ) -> Result<S::Ok, S::Error> {
        self.0.serialize_newtype_struct(name, &Finite(v))
    }

    fn serialize_newtype_variant<T: Serialize + ?Sized>(
        self,
        name: &'static str,
        index: u32,
        variant: &'static str,
        v: &T,
    ) -> Result<S::Ok, S::Error> {
        self.0
            .serialize_newtype_variant(name, index, variant, &Finite(v))
    }

    fn serialize_seq(self, len: Option<usize>) -> Result<Self::SerializeSeq, S::Error> {
        self.0.serialize_seq(len).map(Ser)
    }

    fn serialize_tuple(self, len: usize) -> Result<Self::SerializeTuple, S::Error> {
        self.0.serialize_tuple(len).map(Ser)
    }

    fn serialize_tuple_struct(
        self,
        name: &'static str,
        len: usize,
    ) -> Result<Self::SerializeTupleStruct, S::Error> {
        self.0.serialize_tuple_struct(name, len).map(Ser)
    }

    fn serialize_tuple_variant(
        self,
        name: &'static str,
        index: u32,
        variant: &'static str,
        len: usize,
    ) -> Result<Self::SerializeTupleVariant, S::Error> {
        self.0
            .serialize_tuple_variant(name, index, variant, len)
            .map(Ser)
    }

    fn serialize_map(self, len: Option<usize>) -> Result<Self::SerializeMap, S::Error> {
        self.0.serialize_map(len).map(Ser)
    }

    fn serialize_struct(
        self,
        name: &'static str,
        len: usize,
    ) -> Result<Self::SerializeStruct, S::Error> {
        self.0.serialize_struct(name, len).map(Ser)
    }

    fn serialize_struct_variant(
        self,
        name: &'static str,
        index: u32,
        variant: &'static str,
        len: usize,
    ) -> Result<Self::SerializeStructVariant, S::Error> {
        self.0
            .serialize_struct_variant(name, index, variant, len)
            .map(Ser)
    }

    fn is_human_readable(&self) -> bool {
        self.0.is_human_readable()
    }
}

/// The compound states: one element method each, wrapping the value, and `end`.
macro_rules! compound {
    ($($trait:ident :: $method:ident($($name:ident: $ty:ty),*);)*) => {
        $(impl<S: ser::$trait> ser::$trait for Ser<S> {
            type Ok = S::Ok;
            type Error = S::Error;

            fn $method<T: Serialize + ?Sized>(&mut self, $($name: $ty,)* v: &T) -> Result<(), S::Error> {
                self.0.$method($($name,)* &Finite(v))
            }

            fn end(self) -> Result<S::Ok, S::Error> {
                self.0.end()
            }
        })*
    };
}

compound! {
    SerializeSeq::serialize_element();
    SerializeTuple::serialize_element();
    SerializeTupleStruct::serialize_field();
    SerializeTupleVariant::serialize_field();
    SerializeStruct::serialize_field(key: &'static str);
    SerializeStructVariant::serialize_field(key: &'static str);
}

impl<S: ser::SerializeMap> ser::SerializeMap for Ser<S> {
    type Ok = S::Ok;
    type Error = S::Error;

    fn serialize_key<T: Serialize + ?Sized>(&mut self, key: &T) -> Result<(), S::Error> {
        self.0.serialize_key(&Finite(key))
    }

    fn serialize_value<T: Serialize + ?Sized>(&mut self, v: &T) -> Result<(), S::Error> {
        self.0.serialize_value(&Finite(v))
    }

    fn end(self) -> Result<S::Ok, S::Error> {
        self.0.end()
    }
}

/// A deserializer (or access state, seed or visitor) whose nested values go through the same
/// rule: floats may be the strings `NaN`, `inf`, `-inf`.
struct De<D>(D);

/// Forwards deserializer methods, wrapping the visitor.
macro_rules! forward_de {
    ($($method:ident($($arg:ident: $ty:ty),*);)*) => {
        $(fn $method<V: Visitor<'de>>(self, $($arg: $ty,)* visitor: V) -> Result<V::Value, D::Error> {
            self.0.$method($($arg,)* De(visitor))
        })*
    };
}

impl<'de, D: Deserializer<'de>> Deserializer<'de> for De<D> {
    type Error = D::Error;

    fn deserialize_f64<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, D::Error> {
        self.0.deserialize_any(Float(visitor))
    }

    fn deserialize_f32<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, D::Error> {
        self.0.deserialize_any(Float(visitor))
    }

    forward_de! {
        deserialize_any();
        deserialize_bool();
        deserialize_i8();
        deserialize_i16();
        deserialize_i32();
        deserialize_i64();
        deserialize_i128();
        deserialize_u8();
        deserialize_u16();
        deserialize_u32();
        deserialize_u64();
        deserialize_u128();
        deserialize_char();
        deserialize_str();
        deserialize_string();
        deserialize_bytes();
        deserialize_byte_buf();
        deserialize_option();
        deserialize_unit();
        deserialize_unit_struct(name: &'static str);
        deserialize_newtype_struct(name: &'static str);
        deserialize_seq();
        deserialize_tuple(len: usize);
        deserialize_tuple_struct(name: &'static str, len: usize);
        deserialize_map();
        deserialize_struct(name: &'static str, fields: &'static [&'static str]);
        deserialize_enum(name: &'static str, variants: &'static [&'static str]);
        deserialize_identifier();
        deserialize_ignored_any();
    }

    fn is_human_readable(&self) -> bool {
        self.0.is_human_readable()
    }
}

/// Forwards visitor methods that carry no nested value.
macro_rules! forward_visit {
    ($($method:ident($ty:ty);)*) => {
        $(fn $method<E: de::Error>(self, v: $ty) -> Result<V::Value, E> {
            self.0.$method(v)
        })*
    };
}

impl<'de, V: Visitor<'de>> Visitor<'de> for De<V> {
    type Value = V::Value;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.expecting(f)
    }

    forward_visit! {
        visit_bool(bool);
        visit_i8(i8);
        visit_i16(i16);
        visit_i32(i32);
        visit_i64(i64);
        visit_i128(i128);
        visit_u8(u8);
        visit_u16(u16);
        visit_u32(u32);
        visit_u64(u64);
        visit_u128(u128);
        visit_f32(f32);
        visit_f64(f64);
        visit_char(char);
        visit_str(&str);
        visit_borrowed_str(&'de str);
        visit_string(String);
        visit_bytes(&[u8]);
        visit_borrowed_bytes(&'de [u8]);
        visit_byte_buf(Vec<u8>);
    }

    fn visit_none<E: de::Error>(self) -> Result<V::Value, E> {
        self.0.visit_none()
    }

    fn visit_unit<E: de::Error>(self) -> Result<V::Value, E> {
        self.0.visit_unit()
    }

    fn visit_some<D: Deserializer<'de>>(self, d: D) -> Result<V::Value, D::Error> {
        self.0.visit_some(De(d))
    }

    fn visit_newtype_struct<D: Deserializer<'de>>(self, d: D) -> Result<V::Value, D::Error> {
        self.0.visit_newtype_struct(De(d))
    }

    fn visit_seq<A: de::SeqAccess<'de>>(self, seq: A) -> Result<V::Value, A::Error> {
        self.0.visit_seq(De(seq))
    }

    fn visit_map<A: de::MapAccess<'de>>(self, map: A) -> Result<V::Value, A::Error> {
        self.0.visit_map(De(map))
    }

    fn visit_enum<A: de::EnumAccess<'de>>(self, data: A) -> Result<V::Value, A::Error> {
        self.0.visit_enum(De(data))
    }
}

impl<'de, A: de::SeqAccess<'de>> de::SeqAccess<'de> for De<A> {
    type Error = A::Error;

    fn next_element_seed<T: DeserializeSeed<'de>>(
        &mut self,
        seed: T,
    ) -> Result<Option<T::Value>, A::Error> {
        self.0.next_element_seed(De(seed))
    }

    fn size_hint(&self) -> Option<usize> {
        self.0.size_hint()
    }
}

impl<'de, A: de::MapAccess<'de>> de::MapAccess<'de> for De<A> {
    type Error = A::Error;

    fn next_key_seed<K: DeserializeSeed<'de>>(
        &mut self,
        seed: K,
    ) -> Result<Option<K::Value>, A::Error> {
        self.0.next_key_seed(De(seed))
    }

    fn next_value_seed<T: DeserializeSeed<'de>>(&mut self, seed: T) -> Result<T::Value, A::Error> {
        self.0.next_value_seed(De(seed))
    }

    fn size_hint(&self) -> Option<usize> {
        self.0.size_hint()
    }
}

impl<'de, A: de::EnumAccess<'de>> de::EnumAccess<'de> for De<A> {
    type Error = A::Error;
    type Variant = De<A::Variant>;

    fn variant_seed<T: DeserializeSeed<'de>>(
        self,
        seed: T,
    ) -> Result<(T::Value, De<A::Variant>), A::Error> {
        self.0
            .variant_seed(De(seed))
            .map(|(value, variant)| (value, De(variant)))
    }
}

impl<'de, A: de::VariantAccess<'de>> de::VariantAccess<'de> for De<A> {
    type Error = A::Error;

    fn unit_variant(self) -> Result<(), A::Error> {
        self.0.unit_variant()
    }

    fn newtype_variant_seed<T: DeserializeSeed<'de>>(self, seed: T) -> Result<T::Value, A::Error> {
        self.0.newtype_variant_seed(De(seed))
    }

    fn tuple_variant<V: Visitor<'de>>(self, len: usize, visitor: V) -> Result<V::Value, A::Error> {
        self.0.tuple_variant(len, De(visitor))
    }

    fn struct_variant<V: Visitor<'de>>(
        self,
        fields: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value, A::Error> {
        self.0.struct_variant(fields, De(visitor))
    }
}

impl<'de, T: DeserializeSeed<'de>> DeserializeSeed<'de> for De<T> {
    type Value = T::Value;

    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<T::Value, D::Error> {
        self.0.deserialize(De(d))
    }
}

/// Where a float is asked for: a number, or one of the strings `NaN`, `inf`, `-inf`.
struct Float<V>(V);

impl<'de, V: Visitor<'de>> Visitor<'de> for Float<V> {
    type Value = V::Value;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.expecting(f)?;
        f.write_str(" (or one of the strings NaN, inf, -inf)")
    }

    fn visit_f64<E: de::Error>(self, v: f64) -> Result<V::Value, E> {
        self.0.visit_f64(v)
    }

    fn visit_i64<E: de::Error>(self, v: i64) -> Result<V::Value, E> {
        self.0.visit_i64(v)
    }

    fn visit_u64<E: de::Error>(self, v: u64) -> Result<V::Value, E> {
        self.0.visit_u64(v)
    }

    fn visit_str<E: de::Error>(self, s: &str) -> Result<V::Value, E> {
        match s {
            "NaN" => self.0.visit_f64(f64::NAN),
            "inf" => self.0.visit_f64(f64::INFINITY),
            "-inf" => self.0.visit_f64(f64::NEG_INFINITY),
            other => Err(E::invalid_value(de::Unexpected::Str(other), &self)),
        }
    }
}

#[cfg(test)]
mod tests {
    use serde::{Deserialize, Serialize};

    use super::*;

    #[derive(Debug, Clone, Serialize, Deserialize)]
    enum Shape {
        Point(f64),
        Pair(f32, f64),
        Sphere { radius: f64 },
        Empty,
    }

    #[derive(Debug, Clone, Serialize, Deserialize)]
    struct Deep {
        name: String,
        values: Vec<f64>,
        maybe: Option<f64>,
        pairs: Vec<(String, f32)>,
        shapes: Vec<Shape>,
        nested: Option<Box<Deep>>,
        count: u32,
    }

    fn deep(x: f64) -> Deep {
        Deep {
            name: "NaN".into(),
            values: vec![x, 1.0, -x],
            maybe: Some(x),
            pairs: vec![("inf".into(), x as f32)],
            shapes: vec![
                Shape::Point(x),
                Shape::Pair(x as f32, x),
                Shape::Sphere { radius: x },
                Shape::Empty,
            ],
            nested: Some(Box::new(Deep {
                name: "-inf".into(),
                values: vec![x],
                maybe: None,
                pairs: vec![],
                shapes: vec![Shape::Point(x)],
                nested: None,
                count: 7,
            })),
            count: 3,
        }
    }

    /// Every float of a [`Deep`], in order, and every string: what must survive.
    fn parts(d: &Deep) -> (Vec<u64>, Vec<String>) {
        let mut floats: Vec<f64> = d.values.clone();
        floats.extend(d.maybe);
        floats.extend(d.pairs.iter().map(|p| f64::from(p.1)));
        for s in &d.shapes {
            match s {
                Shape::Point(a) => floats.push(*a),
                Shape::Pair(a, b) => floats.extend([f64::from(*a), *b]),
                Shape::Sphere { radius } => floats.push(*radius),
                Shape::Empty => {}
            }
        }
        let mut strings = vec![d.name.clone()];
        strings.extend(d.pairs.iter().map(|p| p.0.clone()));
        if let Some(n) = &d.nested {
            let (f, s) = parts(n);
            floats.extend(f.into_iter().map(f64::from_bits));
            strings.extend(s);
        }
        (floats.into_iter().map(f64::to_bits).collect(), strings)
    }

    #[test]
    fn non_finite_numbers_survive_at_every_depth_and_strings_stay_strings() {
        for x in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 2.5] {
            let value = deep(x);
            let json = serde_json::to_vec(&Finite(&value)).expect("serialise");
            // Only the two `None`s are null: no number became one.
            let text = String::from_utf8_lossy(&json);
            assert_eq!(text.matches("null").count(), 2, "{text}");
            let back: Deep = from_slice(&json).expect("read back");
            // NaN != NaN: compare the bits (NaN's as the f32 round trip leaves them).
            let norm = |d: &Deep| {
                let (f, s) = parts(d);
                let f: Vec<u64> = f
                    .into_iter()
                    .map(|b| {
                        if f64::from_bits(b).is_nan() {
                            f64::NAN.to_bits()
                        } else {
                            b
                        }
                    })
                    .collect();
                (f, s)
            };
            assert_eq!(norm(&back), norm(&value), "x = {x}");
            assert_eq!(
                (back.count, back.nested.as_ref().map(|n| n.count)),
                (3, Some(7))
            );
        }
    }

    #[test]
    fn plain_serde_json_would_have_lost_them() {
        let json = serde_json::to_vec(&deep(f64::NAN)).expect("serialise");
        assert!(serde_json::from_slice::<Deep>(&json).is_err());
        assert!(
            from_slice::<Deep>(&json).is_err(),
            "a null is no number here either"
        );
    }

    #[test]
    fn a_string_where_a_float_belongs_is_named_in_the_error() {
        let err = from_slice::<Vec<f64>>(br#"[1.0, "nan"]"#).expect_err("not a float");
        let text = err.to_string();
        assert!(
            text.contains("\"nan\"") && text.contains("NaN, inf, -inf"),
            "{text}"
        );
    }
}
