//! Conversions for the certification messages — requests, tasks and results with their
//! evidence — between pong_msgs and the `fmrl_core::certify` types. Everything read is
//! checked (four finite coordinates per corner, ordered corners, known status codes, evidence
//! that is well formed); the pool then checks that a result partitions its task's box and the
//! certificate checker re-checks the evidence, so nothing read here is trusted further.

use fmrl_core::certify::pool::{Task, TaskResult};
use fmrl_core::certify::prove::Proof;
use fmrl_core::certify::search::{Leaf, SearchStats, Status};
use fmrl_core::certify::{ActionSet, ServeBox, ServeSpace};
use fmrl_core::pipeline::certification::Assignment;
use fmrl_core::pong::PongConfig;
use pong_msgs as msg;

use crate::convert::ConversionError;

fn bad(reason: String) -> ConversionError {
    ConversionError::Inconsistent(reason)
}

fn corner(values: &[f32], what: &str) -> Result<[f32; 4], ConversionError> {
    let c: [f32; 4] = values.try_into().map_err(|_| {
        bad(format!("{what} holds {} values, not 4 (x0, vx, vy, p0)", values.len()))
    })?;
    if let Some(v) = c.iter().find(|v| !v.is_finite()) {
        return Err(bad(format!("{what} holds the non-finite value {v}")));
    }
    Ok(c)
}

fn serve_box(lo: &[f32], hi: &[f32]) -> Result<ServeBox, ConversionError> {
    let b = ServeBox { lo: corner(lo, "lo")?, hi: corner(hi, "hi")? };
    if (0..4).any(|d| b.lo[d] > b.hi[d]) {
        return Err(bad(format!("the box's lo {:?} exceeds its hi {:?}", b.lo, b.hi)));
    }
    Ok(b)
}

/// The message of an assignment.
pub fn task_msg(id: msg::MessageId, a: &Assignment) -> msg::CertificationTask {
    msg::CertificationTask {
        id,
        policy_version: a.task.version,
        task_id: a.task.id,
        worker: a.worker.clone(),
        lo: a.task.serves.lo.to_vec(),
        hi: a.task.serves.hi.to_vec(),
        depth: a.task.depth,
        time_limit_seconds: a.time_limit_seconds,
    }
}

/// The assignment a task message states; its box must lie in the serve space of `config`.
pub fn assignment(
    m: &msg::CertificationTask,
    config: &PongConfig,
) -> Result<Assignment, ConversionError> {
    let serves = serve_box(&m.lo, &m.hi)?;
    if !ServeSpace::of(config).bounds.encloses(&serves) {
        return Err(bad(format!("the box {serves:?} is not in the serve space")));
    }
    if !(m.time_limit_seconds.is_finite() && m.time_limit_seconds > 0.0) {
        return Err(bad(format!("time limit {} is not a positive duration", m.time_limit_seconds)));
    }
    let task = Task { id: m.task_id, version: m.policy_version, serves, depth: m.depth };
    Ok(Assignment { task, worker: m.worker.clone(), time_limit_seconds: m.time_limit_seconds })
}

fn status_code(s: Status) -> u8 {
    match s {
        Status::Certified => msg::CertifiedBox::CERTIFIED,
        Status::Failing => msg::CertifiedBox::FAILING,
        Status::Open => msg::CertifiedBox::OPEN,
    }
}

fn box_msg(leaf: &Leaf) -> msg::CertifiedBox {
    let proof = leaf.proof.as_ref().filter(|_| leaf.status == Status::Certified);
    msg::CertifiedBox {
        lo: leaf.serves.lo.to_vec(),
        hi: leaf.serves.hi.to_vec(),
        status: status_code(leaf.status),
        missed: leaf
            .missed
            .filter(|_| leaf.status == Status::Failing)
            .map_or(vec![], |s| s.to_vec()),
        depth: leaf.depth,
        landing_tick: proof.map_or(0, |p| p.landing_tick as u32),
        actions: proof.map_or(vec![], |p| p.actions.iter().map(|a| a.0).collect()),
        anchor: proof.and_then(|p| p.anchor).map_or(vec![], |a| a.to_vec()),
    }
}

/// The message of a task's partition.
pub fn result_msg(
    id: msg::MessageId,
    task: &Task,
    leaves: &[Leaf],
    stats: &SearchStats,
) -> msg::CertificationResult {
    msg::CertificationResult {
        id,
        policy_version: task.version,
        task_id: task.id,
        boxes: leaves.iter().map(box_msg).collect(),
        boxes_tried: stats.boxes_tried,
        bound_passes: stats.bound_passes,
        wall_seconds: stats.seconds,
    }
}

fn leaf(m: &msg::CertifiedBox, index: usize) -> Result<Leaf, ConversionError> {
    let at = |e: ConversionError| bad(format!("box {index}: {e}"));
    let serves = serve_box(&m.lo, &m.hi).map_err(at)?;
    let evidence = !m.actions.is_empty() || m.landing_tick != 0 || !m.anchor.is_empty();
    let (status, missed, proof) = match m.status {
        msg::CertifiedBox::CERTIFIED => {
            if m.actions.len() != m.landing_tick as usize {
                return Err(at(bad(format!(
                    "{} action sets for landing tick {}",
                    m.actions.len(),
                    m.landing_tick
                ))));
            }
            if let Some(a) = m.actions.iter().find(|&&a| a == 0 || a > 7) {
                return Err(at(bad(format!("action set {a} is not a sum of 1, 2 and 4"))));
            }
            let anchor = match m.anchor.as_slice() {
                [] => None,
                [sign, shift] if sign.is_finite() && shift.is_finite() => Some([*sign, *shift]),
                other => return Err(at(bad(format!("anchor {other:?} is not (sign, shift)")))),
            };
            let proof = Proof {
                landing_tick: m.landing_tick as usize,
                actions: m.actions.iter().map(|&a| ActionSet(a)).collect(),
                widest: 0,
                anchor,
            };
            (Status::Certified, None, Some(proof))
        }
        msg::CertifiedBox::FAILING | msg::CertifiedBox::OPEN if evidence => {
            return Err(at(bad("only a certified box carries proof evidence".into())));
        }
        msg::CertifiedBox::FAILING => {
            (Status::Failing, Some(corner(&m.missed, "missed").map_err(at)?), None)
        }
        msg::CertifiedBox::OPEN if m.missed.is_empty() => (Status::Open, None, None),
        msg::CertifiedBox::OPEN => return Err(at(bad("an open box names a missed serve".into()))),
        code => return Err(at(bad(format!("status {code} is not CERTIFIED, FAILING or OPEN")))),
    };
    Ok(Leaf { serves, status, missed, proof, depth: m.depth })
}

/// The task result and the worker's counters a result message states.
pub fn task_result(
    m: &msg::CertificationResult,
) -> Result<(TaskResult, SearchStats), ConversionError> {
    let leaves = m.boxes.iter().enumerate().map(|(i, b)| leaf(b, i)).collect::<Result<_, _>>()?;
    let stats = SearchStats {
        boxes_tried: m.boxes_tried,
        bound_passes: m.bound_passes,
        replays: 0,
        seconds: if m.wall_seconds.is_finite() { m.wall_seconds } else { 0.0 },
        timed_out: false,
    };
    Ok((TaskResult { id: m.task_id, version: m.policy_version, leaves }, stats))
}

#[cfg(test)]
mod tests {
    use std::time::Instant;

    use fmrl_core::certify::prove::Subject;
    use fmrl_core::certify::search::{certify_region, SearchOptions};
    use fmrl_core::pipeline::certification::{CertificationConfig, Stage};

    use super::*;
    use crate::learning::message_id;

    /// A real task and the prover's real partition survive the round trip through the
    /// messages, evidence included.
    #[test]
    fn tasks_and_results_round_trip() {
        let pong = PongConfig::default();
        let config = CertificationConfig { tasks: 512, ..Default::default() };
        let mut stage = Stage::new(&pong, 7, &config, Instant::now());
        let a = stage.on_request("/v", 7, Instant::now()).expect("a task");
        let back = assignment(&task_msg(message_id("/l", 0), &a), &pong).expect("valid");
        assert_eq!(back, a);
        let options =
            SearchOptions { threads: 1, time_limit_seconds: Some(2.0), ..Default::default() };
        let run = certify_region(&pong, &Subject::Oracle, &a.task.serves, &options, &|_| {});
        assert!(run.leaves.iter().any(|l| l.status == Status::Certified));
        let m = result_msg(message_id("/v", 0), &a.task, &run.leaves, &run.stats);
        let (result, stats) = task_result(&m).expect("valid");
        assert_eq!(stats.boxes_tried, run.stats.boxes_tried);
        assert_eq!((result.id, result.version), (a.task.id, 7));
        for (got, sent) in result.leaves.iter().zip(&run.leaves) {
            assert_eq!(
                (got.serves, got.status, got.missed, got.depth),
                (sent.serves, sent.status, sent.missed, sent.depth)
            );
            let evidence = |p: &Option<Proof>| {
                p.as_ref().map(|p| (p.landing_tick, p.actions.clone(), p.anchor))
            };
            assert_eq!(evidence(&got.proof), evidence(&sent.proof));
        }
        assert_eq!(stage.on_result("/v", result, &stats, Instant::now()).map(|_| ()), Ok(()));
    }

    #[test]
    fn malformed_boxes_are_refused_with_the_reason() {
        let good = msg::CertifiedBox {
            lo: vec![0.1, 0.0, -0.02, 0.1],
            hi: vec![0.2, 0.01, -0.01, 0.2],
            status: msg::CertifiedBox::CERTIFIED,
            landing_tick: 2,
            actions: vec![1, 6],
            ..Default::default()
        };
        let refused = |b: msg::CertifiedBox| {
            let m = msg::CertificationResult { boxes: vec![good.clone(), b], ..Default::default() };
            task_result(&m).expect_err("refused").to_string()
        };
        assert!(task_result(&msg::CertificationResult {
            boxes: vec![good.clone()],
            ..Default::default()
        })
        .is_ok());
        assert!(refused(msg::CertifiedBox { lo: vec![0.1; 3], ..good.clone() })
            .contains("box 1: lo holds 3 values"));
        assert!(refused(msg::CertifiedBox { hi: vec![f32::NAN; 4], ..good.clone() })
            .contains("non-finite"));
        assert!(refused(msg::CertifiedBox { lo: vec![0.3, 0.0, -0.02, 0.1], ..good.clone() })
            .contains("exceeds"));
        assert!(refused(msg::CertifiedBox { status: 9, ..good.clone() }).contains("status 9"));
        assert!(refused(msg::CertifiedBox { actions: vec![1], ..good.clone() })
            .contains("landing tick 2"));
        assert!(refused(msg::CertifiedBox { actions: vec![1, 8], ..good.clone() })
            .contains("action set 8"));
        assert!(refused(msg::CertifiedBox { anchor: vec![1.0], ..good.clone() }).contains("anchor"));
        let failing = msg::CertifiedBox {
            status: msg::CertifiedBox::FAILING,
            landing_tick: 0,
            actions: vec![],
            ..good.clone()
        };
        assert!(refused(failing.clone()).contains("missed holds 0 values"));
        assert!(refused(msg::CertifiedBox { landing_tick: 1, ..failing }).contains("evidence"));
        let open = msg::CertifiedBox {
            status: msg::CertifiedBox::OPEN,
            landing_tick: 0,
            actions: vec![],
            missed: vec![0.1; 4],
            ..good.clone()
        };
        assert!(refused(open).contains("open box names a missed serve"));
    }

    #[test]
    fn tasks_outside_the_serve_space_or_without_a_budget_are_refused() {
        let pong = PongConfig::default();
        let space = ServeSpace::of(&pong).bounds;
        let task = msg::CertificationTask {
            lo: space.lo.to_vec(),
            hi: space.hi.to_vec(),
            time_limit_seconds: 1.0,
            ..Default::default()
        };
        assert!(assignment(&task, &pong).is_ok());
        let mut wide = task.clone();
        wide.hi[0] = 2.0;
        assert!(assignment(&wide, &pong)
            .unwrap_err()
            .to_string()
            .contains("not in the serve space"));
        let forever = msg::CertificationTask { time_limit_seconds: f64::INFINITY, ..task };
        assert!(assignment(&forever, &pong).unwrap_err().to_string().contains("time limit"));
    }
}
