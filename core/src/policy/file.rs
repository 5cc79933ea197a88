//! The policy file format (`.fmrlpol`), version 1. All integers and floats little-endian:
//!
//! | bytes | content |
//! |---|---|
//! | 8 | magic `FMRLPOL\n` |
//! | 4 | format version, `u32` (this build: 1) |
//! | 4 | header length `H`, `u32` |
//! | H | header, UTF-8 JSON: `{"layer_sizes": [5, 32, 32, 3], "version": 7, "info": {...}}` |
//! | 4·n | parameters, `f32`: input offset, input scale (one per input), then per layer its weights row-major `(outputs, inputs)` and its biases |
//! | 4 | CRC-32 (IEEE) of every preceding byte |
//!
//! Floats are stored as raw bits so a saved policy reloads bit for bit; the JSON header holds
//! only integers and provenance. A file is refused if the magic, version, length, checksum or
//! shapes are wrong, or if any parameter is NaN or infinite.

use std::collections::BTreeMap;
use std::path::Path;

use ndarray::{Array1, Array2};
use serde::{Deserialize, Serialize};

use super::{Dense, Mlp, Policy, PolicyError, MAX_LAYER_WIDTH};

/// First eight bytes of every policy file.
pub const MAGIC: &[u8; 8] = b"FMRLPOL\n";
/// The format version this build reads and writes.
pub const FORMAT_VERSION: u32 = 1;
const MAX_HEADER: usize = 1 << 20;

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Header {
    layer_sizes: Vec<usize>,
    version: u64,
    #[serde(default)]
    info: BTreeMap<String, serde_json::Value>,
}

impl Policy {
    /// Encodes the policy in the file format.
    pub fn to_bytes(&self) -> Vec<u8> {
        let header = Header {
            layer_sizes: self.net.layer_sizes(),
            version: self.version,
            info: self.info.clone(),
        };
        // Serialising a struct of integers and JSON values cannot fail.
        let header = serde_json::to_vec(&header).unwrap_or_default();
        let mut out = Vec::with_capacity(24 + header.len() + 4 * self.net.parameter_count());
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        out.extend_from_slice(&(header.len() as u32).to_le_bytes());
        out.extend_from_slice(&header);
        let mut put = |values: &mut dyn Iterator<Item = &f32>| {
            for v in values {
                out.extend_from_slice(&v.to_le_bytes());
            }
        };
        put(&mut self.net.input_offset().iter());
        put(&mut self.net.input_scale().iter());
        for layer in self.net.layers() {
            put(&mut layer.weights.iter());
            put(&mut layer.bias.iter());
        }
        let crc = crc32fast::hash(&out);
        out.extend_from_slice(&crc.to_le_bytes());
        out
    }

    /// Decodes a policy file's bytes, refusing anything malformed.
    pub fn from_bytes(bytes: &[u8]) -> Result<Policy, PolicyError> {
        let bad = |msg: &str| PolicyError::Format(msg.to_string());
        if bytes.len() < 20 || &bytes[..8] != MAGIC {
            return Err(bad("missing the FMRLPOL magic bytes (is this a policy file?)"));
        }
        let version = read_u32(bytes, 8);
        if version != FORMAT_VERSION {
            return Err(PolicyError::UnsupportedVersion {
                found: version,
                supported: FORMAT_VERSION,
            });
        }
        let (body, crc) = bytes.split_at(bytes.len() - 4);
        if crc32fast::hash(body) != read_u32(crc, 0) {
            return Err(bad("checksum mismatch (the file is truncated or corrupt)"));
        }
        let header_len = read_u32(bytes, 12) as usize;
        if header_len > MAX_HEADER || 16 + header_len > body.len() {
            return Err(bad("header length runs past the end of the file"));
        }
        let header: Header = serde_json::from_slice(&body[16..16 + header_len])
            .map_err(|e| PolicyError::Format(format!("header is not valid JSON: {e}")))?;
        let sizes = &header.layer_sizes;
        if sizes.len() < 2 || sizes.iter().any(|&s| s == 0 || s > MAX_LAYER_WIDTH) {
            return Err(PolicyError::Shape(format!("unusable layer sizes {sizes:?}")));
        }
        let expected: usize =
            2 * sizes[0] + sizes.windows(2).map(|p| p[0] * p[1] + p[1]).sum::<usize>();
        let params = &body[16 + header_len..];
        if params.len() != 4 * expected {
            return Err(PolicyError::Shape(format!(
                "layer sizes {sizes:?} need {expected} parameters, the file holds {}",
                params.len() / 4
            )));
        }
        let mut floats =
            params.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]));
        let mut take = |n: usize| floats.by_ref().take(n).collect::<Vec<f32>>();
        let offset = take(sizes[0]);
        let scale = take(sizes[0]);
        let mut layers = Vec::with_capacity(sizes.len() - 1);
        for pair in sizes.windows(2) {
            let (inputs, outputs) = (pair[0], pair[1]);
            let weights = Array2::from_shape_vec((outputs, inputs), take(inputs * outputs))
                .map_err(|e| PolicyError::Shape(e.to_string()))?;
            let bias = Array1::from(take(outputs));
            layers.push(Dense { weights, bias });
        }
        let net = Mlp::from_parts(layers, offset, scale)?;
        let mut policy = Policy::from_net(net)?;
        policy.version = header.version;
        policy.info = header.info;
        Ok(policy)
    }

    /// Writes the policy to `path` atomically (a temporary file renamed into place), so a
    /// crash never leaves a half-written policy behind.
    pub fn save(&self, path: &Path) -> Result<(), PolicyError> {
        crate::files::write_atomically(path, &self.to_bytes())?;
        Ok(())
    }

    /// Reads and checks a policy file.
    pub fn load(path: &Path) -> Result<Policy, PolicyError> {
        Policy::from_bytes(&std::fs::read(path)?)
    }
}

fn read_u32(bytes: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]])
}
