//! `tf.train.Example` in protobuf wire format (tensorflow/core/example/example.proto,
//! feature.proto), the few messages TFDS's records are made of:
//!
//! ```text
//! Example   { Features features = 1; }
//! Features  { map<string, Feature> feature = 1; }      // entries: key = 1, value = 2
//! Feature   { oneof kind { BytesList bytes_list = 1; FloatList float_list = 2;
//!                          Int64List int64_list = 3; } }
//! BytesList { repeated bytes value = 1; }
//! FloatList { repeated float value = 1 [packed = true]; }
//! Int64List { repeated int64 value = 1 [packed = true]; }
//! ```
//!
//! Map entries are written in key order (protobuf leaves a map's order to the writer; a
//! `BTreeMap` fixes it), so the same features give the same bytes.

use std::collections::BTreeMap;

/// One feature's values.
#[derive(Clone, Debug, PartialEq)]
pub enum Feature {
    Bytes(Vec<Vec<u8>>),
    Float(Vec<f32>),
    Int64(Vec<i64>),
}

/// The wire type of bytes and messages.
const LENGTH_DELIMITED: u8 = 2;

fn put_varint(out: &mut Vec<u8>, mut value: u64) {
    while value >= 0x80 {
        out.push((value as u8) | 0x80);
        value >>= 7;
    }
    out.push(value as u8);
}

fn varint_len(mut value: u64) -> usize {
    let mut n = 1;
    while value >= 0x80 {
        value >>= 7;
        n += 1;
    }
    n
}

fn put_tag(out: &mut Vec<u8>, field: u32, wire_type: u8) {
    put_varint(out, ((field as u64) << 3) | wire_type as u64);
}

/// A length-delimited field of `len` bytes whose body `body` writes.
fn put_message(out: &mut Vec<u8>, field: u32, len: usize, body: impl FnOnce(&mut Vec<u8>)) {
    put_tag(out, field, LENGTH_DELIMITED);
    put_varint(out, len as u64);
    let start = out.len();
    body(out);
    debug_assert_eq!(
        out.len() - start,
        len,
        "a message's length is computed beside it"
    );
}

/// The encoded length of a length-delimited field (tag of field ≤ 15, length, body).
fn field_len(body: usize) -> usize {
    1 + varint_len(body as u64) + body
}

impl Feature {
    /// The length of the list message (BytesList, FloatList or Int64List).
    fn list_len(&self) -> usize {
        match self {
            Feature::Bytes(values) => values.iter().map(|v| field_len(v.len())).sum(),
            Feature::Float(values) if values.is_empty() => 0,
            Feature::Float(values) => field_len(4 * values.len()),
            Feature::Int64(values) if values.is_empty() => 0,
            Feature::Int64(values) => field_len(Self::packed_int64_len(values)),
        }
    }

    fn packed_int64_len(values: &[i64]) -> usize {
        values.iter().map(|&v| varint_len(v as u64)).sum()
    }

    /// The length of the `Feature` message.
    fn encoded_len(&self) -> usize {
        field_len(self.list_len())
    }

    fn encode(&self, out: &mut Vec<u8>) {
        let list_len = self.list_len();
        match self {
            Feature::Bytes(values) => put_message(out, 1, list_len, |out| {
                for value in values {
                    put_message(out, 1, value.len(), |out| out.extend_from_slice(value));
                }
            }),
            Feature::Float(values) => put_message(out, 2, list_len, |out| {
                if !values.is_empty() {
                    put_message(out, 1, 4 * values.len(), |out| {
                        for value in values {
                            out.extend_from_slice(&value.to_le_bytes());
                        }
                    });
                }
            }),
            Feature::Int64(values) => put_message(out, 3, list_len, |out| {
                if !values.is_empty() {
                    put_message(out, 1, Self::packed_int64_len(values), |out| {
                        for &value in values {
                            put_varint(out, value as u64);
                        }
                    });
                }
            }),
        }
    }
}

/// The serialized `tf.train.Example` of `features`, entries in key order.
pub fn encode_example(features: &BTreeMap<String, Feature>) -> Vec<u8> {
    let entry_len =
        |key: &str, feature: &Feature| field_len(key.len()) + field_len(feature.encoded_len());
    let features_len: usize = features
        .iter()
        .map(|(key, feature)| field_len(entry_len(key, feature)))
        .sum();
    let mut out = Vec::with_capacity(field_len(features_len));
    put_message(&mut out, 1, features_len, |out| {
        for (key, feature) in features {
            put_message(out, 1, entry_len(key, feature), |out| {
                put_message(out, 1, key.len(), |out| {
                    out.extend_from_slice(key.as_bytes())
                });
                put_message(out, 2, feature.encoded_len(), |out| feature.encode(out));
            });
        }
    });
    out
}

#[cfg(test)]
pub(crate) mod decode {
    //! A small protobuf decoder of the messages above, for tests: it reads what any writer may
    //! produce (unpacked repeated numbers too), so it checks the encoder, not itself.
    use super::*;

    const VARINT: u8 = 0;

    fn varint(bytes: &[u8], at: &mut usize) -> u64 {
        let mut value = 0u64;
        let mut shift = 0;
        loop {
            let byte = bytes[*at];
            *at += 1;
            value |= ((byte & 0x7F) as u64) << shift;
            if byte < 0x80 {
                return value;
            }
            shift += 7;
        }
    }

    /// The fields of a message: (field number, wire type, payload or varint value).
    fn fields(bytes: &[u8]) -> Vec<(u32, u8, Vec<u8>, u64)> {
        let mut at = 0;
        let mut out = Vec::new();
        while at < bytes.len() {
            let tag = varint(bytes, &mut at);
            let (field, wire) = ((tag >> 3) as u32, (tag & 7) as u8);
            match wire {
                VARINT => out.push((field, wire, Vec::new(), varint(bytes, &mut at))),
                LENGTH_DELIMITED => {
                    let n = varint(bytes, &mut at) as usize;
                    out.push((field, wire, bytes[at..at + n].to_vec(), 0));
                    at += n;
                }
                5 => {
                    out.push((field, wire, bytes[at..at + 4].to_vec(), 0));
                    at += 4;
                }
                other => panic!("wire type {other}"),
            }
        }
        out
    }

    fn feature(bytes: &[u8]) -> Feature {
        let [(kind, _, ref list, _)] = fields(bytes)[..] else {
            panic!("a Feature holds one list");
        };
        let values = fields(list);
        match kind {
            1 => Feature::Bytes(values.into_iter().map(|v| v.2).collect()),
            2 => Feature::Float(
                values
                    .iter()
                    .flat_map(|v| v.2.chunks_exact(4))
                    .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
                    .collect(),
            ),
            3 => Feature::Int64(
                values
                    .iter()
                    .flat_map(|(_, wire, payload, value)| match *wire {
                        VARINT => vec![*value as i64],
                        _ => {
                            let (mut at, mut out) = (0, Vec::new());
                            while at < payload.len() {
                                out.push(varint(payload, &mut at) as i64);
                            }
                            out
                        }
                    })
                    .collect(),
            ),
            other => panic!("Feature field {other}"),
        }
    }

    /// The features of a serialized Example, and the keys in the order they were written.
    pub fn decode_example(bytes: &[u8]) -> (BTreeMap<String, Feature>, Vec<String>) {
        let [(1, _, features, _)] = &fields(bytes)[..] else {
            panic!("an Example holds its Features");
        };
        let (mut map, mut order) = (BTreeMap::new(), Vec::new());
        for (field, _, entry, _) in fields(features) {
            assert_eq!(field, 1);
            let parts = fields(&entry);
            let key = String::from_utf8(parts[0].2.clone()).unwrap();
            order.push(key.clone());
            map.insert(key, feature(&parts[1].2));
        }
        (map, order)
    }
}

#[cfg(test)]
mod tests {
    use super::decode::decode_example;
    use super::*;

    fn tiny() -> BTreeMap<String, Feature> {
        BTreeMap::from([
            ("steps/is_first".into(), Feature::Int64(vec![1, 0])),
            ("steps/discount".into(), Feature::Float(vec![1.0, 1.0])),
            (
                "steps/large".into(),
                Feature::Int64(vec![-1, 300, i64::MAX]),
            ),
            ("empty".into(), Feature::Float(vec![])),
            (
                "text".into(),
                Feature::Bytes(vec![b"put the cube".to_vec(), vec![]]),
            ),
        ])
    }

    #[test]
    fn an_example_decodes_back_with_its_keys_in_order() {
        let bytes = encode_example(&tiny());
        let (features, order) = decode_example(&bytes);
        assert_eq!(features, tiny());
        let mut sorted = order.clone();
        sorted.sort();
        assert_eq!(order, sorted);
    }

    #[test]
    fn the_bytes_are_those_tensorflow_writes_for_one_entry() {
        // `steps/is_first` = [1, 0], as in a record TFDS wrote (bytes checked with
        // tf.train.Example.SerializeToString in TensorFlow 2.20).
        let one = BTreeMap::from([("steps/is_first".to_string(), Feature::Int64(vec![1, 0]))]);
        let mut want = vec![0x0A, 0x1A, 0x0A, 0x18, 0x0A, 0x0E];
        want.extend_from_slice(b"steps/is_first");
        want.extend_from_slice(&[0x12, 0x06, 0x1A, 0x04, 0x0A, 0x02, 0x01, 0x00]);
        assert_eq!(encode_example(&one), want);
        // A negative int64 is ten bytes (two's complement), as protobuf writes it.
        let negative = BTreeMap::from([("n".to_string(), Feature::Int64(vec![-1]))]);
        let bytes = encode_example(&negative);
        assert_eq!(
            &bytes[bytes.len() - 10..],
            &[0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0x01]
        );
    }

    #[test]
    fn same_features_same_bytes() {
        assert_eq!(encode_example(&tiny()), encode_example(&tiny()));
    }
}
