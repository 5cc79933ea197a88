//! The certificate file: JSON Lines, a header then one box per line.
//!
//! Header: format version, the subject (policy hash or `oracle`), the game, the serve space,
//! the method and its settings, counts per status, fractions of `S` by volume, and the run's
//! counters. A box: `{"lo": [x0, vx, vy, p0], "hi": [...], "status": ..., "serve": [...]}` with
//! `serve` for failing boxes; certified boxes carry their evidence: the landing tick and, per
//! tick, the actions the prover found possible as one hexadecimal digit each (1 Left, 2 Stay,
//! 4 Right, sums for several). Numbers are written as `f64` (every `f32` is one, and `f64`
//! text reads back exactly), and read back only if they are `f32` values.

use std::io::{BufRead, Write};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::policy::Policy;
use crate::pong::PongConfig;

use super::search::{Leaf, SearchOptions, SearchResult, SearchStats, Status};
use super::{ServeBox, ServeSpace};

/// Version of the certificate format.
pub const CERT_FORMAT: u32 = 1;
/// Name of the method this module's prover implements.
pub const METHOD: &str = "ball tube + paddle spans + f32-sound interval bounds";
/// The relational method's name in the header.
pub const RELATIONAL_METHOD: &str =
    "ball tube + paddle spans relative to the landing map + f32-sound symbolic bounds";

/// Why a certificate could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum CertError {
    /// Reading or writing failed.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// A line is not what the format says.
    #[error("line {line}: {reason}")]
    Format {
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        reason: String,
    },
}

/// What was certified.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum SubjectId {
    /// A network policy, by the SHA-256 of its parameters ([`policy_hash`]).
    Policy {
        /// Hex digest.
        sha256: String,
        /// Layer sizes.
        layers: Vec<usize>,
    },
    /// The `oracle` controller.
    Oracle,
}

/// Counts of boxes per status.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Counts {
    /// Certified boxes.
    pub certified: u64,
    /// Failing boxes.
    pub failing: u64,
    /// Open boxes.
    pub open: u64,
}

impl Counts {
    /// All boxes.
    pub fn total(&self) -> u64 {
        self.certified + self.failing + self.open
    }
}

/// Fractions of the serve space's volume per status.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Fractions {
    /// Certified.
    pub certified: f64,
    /// Failing.
    pub failing: f64,
    /// Open.
    pub open: f64,
}

/// The method and its settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Method {
    /// [`METHOD`].
    pub name: String,
    /// Search settings.
    pub options: SearchOptions,
    /// The prover's exclusion margin.
    pub exclusion_margin: f64,
}

/// The first line.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// [`CERT_FORMAT`].
    pub fmrl_certificate: u32,
    /// What was certified.
    pub subject: SubjectId,
    /// The game.
    pub game: PongConfig,
    /// The game's serve space `S`.
    pub serve_space: WireBox,
    /// The part of `S` the boxes partition (all of `S` unless a run was asked for less).
    pub region: WireBox,
    /// How.
    pub method: Method,
    /// Boxes per status.
    pub counts: Counts,
    /// Volume fractions of the region per status.
    pub fractions: Fractions,
    /// Counters of the run (its seconds among them).
    pub stats: SearchStats,
}

/// A box as written: `f64` numbers that must be `f32` values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WireBox {
    /// Lower corner.
    pub lo: [f64; 4],
    /// Upper corner.
    pub hi: [f64; 4],
}

/// One box line.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxLine {
    /// Lower corner.
    pub lo: [f64; 4],
    /// Upper corner.
    pub hi: [f64; 4],
    /// Label.
    pub status: Status,
    /// A missed serve (failing boxes).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub serve: Option<[f64; 4]>,
    /// Landing tick (certified boxes).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ticks: Option<usize>,
    /// Per-tick action sets (certified boxes).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub actions: Option<String>,
    /// The landing map `[sign, shift]` relative paddle spans refer to (relational proofs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub anchor: Option<[f64; 2]>,
}

/// A certificate in memory.
#[derive(Clone, Debug, PartialEq)]
pub struct Certificate {
    /// The header.
    pub header: Header,
    /// The boxes, in file order.
    pub boxes: Vec<BoxLine>,
}

/// SHA-256 over a policy's layer sizes and every parameter's bits (normalisation, weights,
/// biases), independent of its version number and provenance.
pub fn policy_hash(policy: &Policy) -> String {
    let mut h = Sha256::new();
    for s in policy.net.layer_sizes() {
        h.update((s as u64).to_le_bytes());
    }
    let mut put = |values: &mut dyn Iterator<Item = &f32>| {
        for v in values {
            h.update(v.to_le_bytes());
        }
    };
    put(&mut policy.net.input_offset().iter());
    put(&mut policy.net.input_scale().iter());
    for layer in policy.net.layers() {
        put(&mut layer.weights.iter());
        put(&mut layer.bias.iter());
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// The subject id of a policy.
pub fn policy_id(policy: &Policy) -> SubjectId {
    SubjectId::Policy { sha256: policy_hash(policy), layers: policy.net.layer_sizes() }
}

fn wide(v: [f32; 4]) -> [f64; 4] {
    v.map(f64::from)
}

/// Counts and volume fractions of a partition of `region`.
pub fn tally<'a>(
    region: &ServeBox,
    boxes: impl Iterator<Item = (&'a ServeBox, Status)>,
) -> (Counts, Fractions) {
    let mut counts = Counts::default();
    let mut fractions = Fractions::default();
    let volume = region.volume();
    for (b, status) in boxes {
        let f = b.volume() / volume;
        match status {
            Status::Certified => {
                counts.certified += 1;
                fractions.certified += f;
            }
            Status::Failing => {
                counts.failing += 1;
                fractions.failing += f;
            }
            Status::Open => {
                counts.open += 1;
                fractions.open += f;
            }
        }
    }
    (counts, fractions)
}

impl Certificate {
    /// The certificate of a search result.
    pub fn new(
        subject: SubjectId,
        config: &PongConfig,
        region: &ServeBox,
        options: &SearchOptions,
        result: &SearchResult,
    ) -> Certificate {
        let space = ServeSpace::of(config);
        let (counts, fractions) =
            tally(region, result.leaves.iter().map(|l| (&l.serves, l.status)));
        let header = Header {
            fmrl_certificate: CERT_FORMAT,
            subject,
            game: config.clone(),
            serve_space: WireBox { lo: wide(space.bounds.lo), hi: wide(space.bounds.hi) },
            region: WireBox { lo: wide(region.lo), hi: wide(region.hi) },
            method: Method {
                name: if options.relational { RELATIONAL_METHOD } else { METHOD }.into(),
                options: options.clone(),
                exclusion_margin: super::bound::EXCLUSION_MARGIN,
            },
            counts,
            fractions,
            stats: result.stats.clone(),
        };
        let boxes = result.leaves.iter().map(box_line).collect();
        Certificate { header, boxes }
    }

    /// Writes the certificate as JSON Lines.
    pub fn write(&self, out: &mut impl Write) -> Result<(), CertError> {
        let line = |v: &dyn erased::Json| v.to_line();
        writeln!(out, "{}", line(&self.header))?;
        for b in &self.boxes {
            writeln!(out, "{}", line(b))?;
        }
        out.flush()?;
        Ok(())
    }

    /// Reads a certificate, refusing malformed lines and numbers that are not `f32` values.
    pub fn read(input: impl BufRead) -> Result<Certificate, CertError> {
        let mut lines = input.lines().enumerate();
        let header: Header = match lines.next() {
            Some((_, line)) => parse(1, &line?)?,
            None => {
                return Err(CertError::Format { line: 1, reason: "empty file: no header".into() })
            }
        };
        if header.fmrl_certificate != CERT_FORMAT {
            return Err(CertError::Format {
                line: 1,
                reason: format!(
                    "certificate format {} is not supported (this build reads {CERT_FORMAT})",
                    header.fmrl_certificate
                ),
            });
        }
        let mut boxes = Vec::new();
        for (i, line) in lines {
            let line = line?;
            if line.trim().is_empty() {
                continue;
            }
            let b: BoxLine = parse(i + 1, &line)?;
            for v in b.lo.iter().chain(&b.hi).chain(b.serve.iter().flatten()) {
                if !is_f32(*v) {
                    return Err(CertError::Format {
                        line: i + 1,
                        reason: format!("{v} is not an f32 value"),
                    });
                }
            }
            boxes.push(b);
        }
        Ok(Certificate { header, boxes })
    }
}

/// Whether `v` is exactly an `f32` value.
pub fn is_f32(v: f64) -> bool {
    v.is_finite() && f64::from(v as f32) == v
}

/// The `f32` box of a line (call after [`Certificate::read`] checked the numbers).
pub fn narrow(lo: &[f64; 4], hi: &[f64; 4]) -> ServeBox {
    ServeBox { lo: lo.map(|v| v as f32), hi: hi.map(|v| v as f32) }
}

fn box_line(leaf: &Leaf) -> BoxLine {
    BoxLine {
        lo: wide(leaf.serves.lo),
        hi: wide(leaf.serves.hi),
        status: leaf.status,
        serve: leaf.missed.map(wide),
        ticks: leaf.proof.as_ref().map(|p| p.landing_tick),
        actions: leaf.proof.as_ref().map(|p| p.actions.iter().map(|a| a.digit()).collect()),
        anchor: leaf.proof.as_ref().and_then(|p| p.anchor).map(|a| a.map(f64::from)),
    }
}

fn parse<T: serde::de::DeserializeOwned>(line: usize, text: &str) -> Result<T, CertError> {
    serde_json::from_str(text).map_err(|e| CertError::Format { line, reason: e.to_string() })
}

mod erased {
    /// Serialises any of the certificate's lines.
    pub trait Json {
        fn to_line(&self) -> String;
    }
    impl<T: serde::Serialize> Json for T {
        fn to_line(&self) -> String {
            // The lines hold only numbers, strings and plain structs: encoding cannot fail.
            serde_json::to_string(self).unwrap_or_default()
        }
    }
}

/// A certificate in numbers: what `fmrl certify --json` prints and `fmrl.certify` returns.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// What was certified.
    pub subject: SubjectId,
    /// Boxes in all.
    pub boxes: u64,
    /// Certified boxes.
    pub certified: u64,
    /// Failing boxes.
    pub failing: u64,
    /// Open boxes.
    pub open: u64,
    /// Certified fraction of the region's volume.
    pub certified_fraction: f64,
    /// Failing fraction.
    pub failing_fraction: f64,
    /// Open fraction.
    pub open_fraction: f64,
    /// Prover's wall seconds.
    pub seconds: f64,
    /// Whether the time limit ended the run.
    pub timed_out: bool,
    /// Boxes tried.
    pub boxes_tried: u64,
    /// Boxes tried per second.
    pub boxes_per_second: f64,
    /// Bound passes.
    pub bound_passes: u64,
    /// Bound passes per second.
    pub bound_passes_per_second: f64,
    /// The serve of every failing box.
    pub failing_serves: Vec<[f32; 4]>,
}

impl Summary {
    /// The summary of a certificate.
    pub fn of(cert: &Certificate) -> Summary {
        let h = &cert.header;
        let seconds = h.stats.seconds.max(1e-9);
        Summary {
            subject: h.subject.clone(),
            boxes: h.counts.total(),
            certified: h.counts.certified,
            failing: h.counts.failing,
            open: h.counts.open,
            certified_fraction: h.fractions.certified,
            failing_fraction: h.fractions.failing,
            open_fraction: h.fractions.open,
            seconds: h.stats.seconds,
            timed_out: h.stats.timed_out,
            boxes_tried: h.stats.boxes_tried,
            boxes_per_second: h.stats.boxes_tried as f64 / seconds,
            bound_passes: h.stats.bound_passes,
            bound_passes_per_second: h.stats.bound_passes as f64 / seconds,
            failing_serves: cert
                .boxes
                .iter()
                .filter(|b| b.status == Status::Failing)
                .filter_map(|b| b.serve.map(|s| s.map(|v| v as f32)))
                .collect(),
        }
    }
}
