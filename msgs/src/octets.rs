//! `uint8[]` fields through serde's byte-string calls. The CDR is the same as for any sequence
//! (a `uint32` count, then the bytes), but ros2-client's CDR codec copies a byte string in one
//! go where a `Vec<u8>` goes element by element (with `Trajectory.actions` as byte strings, the
//! recorder's forwarding task fell from 30% to 18% of its profile). Formats without byte strings
//! (JSON) still see an array.

use serde::de::{Deserializer, SeqAccess, Visitor};
use serde::Serializer;

/// Serialises `bytes` as a byte string.
pub fn serialize<S: Serializer>(bytes: &[u8], serializer: S) -> Result<S::Ok, S::Error> {
    serializer.serialize_bytes(bytes)
}

/// Reads a byte string, or a sequence of `u8` from formats that have no byte strings.
pub fn deserialize<'de, D: Deserializer<'de>>(deserializer: D) -> Result<Vec<u8>, D::Error> {
    deserializer.deserialize_byte_buf(Octets)
}

struct Octets;

impl<'de> Visitor<'de> for Octets {
    type Value = Vec<u8>;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("a sequence of uint8")
    }

    fn visit_bytes<E: serde::de::Error>(self, v: &[u8]) -> Result<Vec<u8>, E> {
        Ok(v.to_vec())
    }

    fn visit_byte_buf<E: serde::de::Error>(self, v: Vec<u8>) -> Result<Vec<u8>, E> {
        Ok(v)
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Vec<u8>, A::Error> {
        // The hint comes from the input: cap it so a lying length cannot allocate much.
        let mut out = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(1 << 16));
        while let Some(b) = seq.next_element()? {
            out.push(b);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use byteorder::{BigEndian, LittleEndian};
    use serde::{Deserialize, Serialize};

    /// A `uint8[]` between fields that need alignment, element by element.
    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct Plain {
        before: u8,
        bytes: Vec<u8>,
        after: u64,
        nested: Vec<Vec<u8>>,
    }

    /// The same through this module.
    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct Fast {
        before: u8,
        #[serde(with = "super")]
        bytes: Vec<u8>,
        after: u64,
        nested: Vec<Inner>,
    }

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct Inner(#[serde(with = "super")] Vec<u8>);

    #[test]
    fn cdr_bytes_are_those_of_a_plain_sequence_both_ways() {
        for len in [0usize, 1, 3, 4, 7, 300] {
            let bytes: Vec<u8> = (0..len).map(|i| (i * 37 % 251) as u8).collect();
            let nested = vec![bytes.clone(), vec![9], Vec::new()];
            let plain = Plain { before: 5, bytes: bytes.clone(), after: u64::MAX - 3, nested };
            let fast = Fast {
                before: 5,
                bytes,
                after: u64::MAX - 3,
                nested: plain.nested.iter().cloned().map(Inner).collect(),
            };
            let le = cdr_encoding::to_vec::<_, LittleEndian>(&plain).unwrap();
            assert_eq!(le, cdr_encoding::to_vec::<_, LittleEndian>(&fast).unwrap(), "len {len}");
            let be = cdr_encoding::to_vec::<_, BigEndian>(&plain).unwrap();
            assert_eq!(be, cdr_encoding::to_vec::<_, BigEndian>(&fast).unwrap(), "len {len}");
            let (decoded, _) = cdr_encoding::from_bytes::<Fast, LittleEndian>(&le).unwrap();
            assert_eq!(decoded, fast);
            let (decoded, _) = cdr_encoding::from_bytes::<Fast, BigEndian>(&be).unwrap();
            assert_eq!(decoded, fast);
        }
    }

    #[test]
    fn json_keeps_an_array_of_numbers() {
        let fast = Inner(vec![0, 7, 255]);
        let text = serde_json::to_string(&fast).unwrap();
        assert_eq!(text, "[0,7,255]");
        assert_eq!(serde_json::from_str::<Inner>(&text).unwrap(), fast);
    }

    #[test]
    fn a_count_beyond_the_input_is_an_error() {
        let mut le = cdr_encoding::to_vec::<_, LittleEndian>(&Inner(vec![1, 2, 3])).unwrap();
        le[0] = 200;
        assert!(cdr_encoding::from_bytes::<Inner, LittleEndian>(&le).is_err());
    }
}
