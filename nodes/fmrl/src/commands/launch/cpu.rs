//! CPU time of the node processes, sampled while the pipeline runs, and split by the learner's
//! phases afterwards (the learner's summary says when each phase began).

use std::collections::BTreeMap;

use serde::Serialize;

/// Clock ticks per second of /proc's utime and stime (USER_HZ: 100 on every Linux ABI).
const USER_HZ: f64 = 100.0;

/// CPU seconds (user + system, all threads) a live process has used, from /proc/PID/stat.
pub fn process_cpu_seconds(pid: u32) -> Option<f64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name is in parentheses and may contain spaces: fields follow the last ')'.
    let rest = &text[text.rfind(')')? + 1..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    // After the name: state is field 3 of stat(5), utime 14 and stime 15.
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    Some((utime + stime) / USER_HZ)
}

/// Cumulative CPU seconds per node kind (binary), over time.
#[derive(Default)]
pub struct CpuTimeline {
    samples: Vec<(f64, BTreeMap<String, f64>)>,
}

/// One phase's wall time and CPU.
#[derive(Serialize, Debug, PartialEq)]
pub struct PhaseCpu {
    /// The learner's phase.
    pub phase: String,
    /// Wall seconds.
    pub wall_seconds: f64,
    /// CPU seconds used by all nodes in the phase.
    pub cpu_seconds: f64,
    /// CPU seconds per node kind.
    pub cpu_by_node: BTreeMap<String, f64>,
}

impl CpuTimeline {
    /// Records the cumulative CPU per node kind at Unix time `at`.
    pub fn record(&mut self, at: f64, cumulative: BTreeMap<String, f64>) {
        self.samples.push((at, cumulative));
    }

    /// The last sample taken at or before `at` (the first one if none is).
    fn at(&self, at: f64) -> Option<&BTreeMap<String, f64>> {
        let after = self.samples.partition_point(|(t, _)| *t <= at);
        self.samples.get(after.saturating_sub(1)).map(|(_, m)| m)
    }

    /// Wall time and CPU of each phase that began at `starts` (phase, Unix time), the last one
    /// ending at `end`. A phase named `done` is the end marker and gets no row.
    pub fn by_phase(&self, starts: &[(String, f64)], end: f64) -> Vec<PhaseCpu> {
        let mut rows = Vec::new();
        for (i, (phase, start)) in starts.iter().enumerate() {
            if phase == "done" {
                continue;
            }
            let stop = starts.get(i + 1).map_or(end, |(_, t)| *t);
            let (Some(a), Some(b)) = (self.at(*start), self.at(stop)) else { continue };
            let cpu_by_node: BTreeMap<String, f64> = b
                .iter()
                .map(|(k, v)| (k.clone(), (v - a.get(k).copied().unwrap_or(0.0)).max(0.0)))
                .collect();
            rows.push(PhaseCpu {
                phase: phase.clone(),
                wall_seconds: stop - start,
                cpu_seconds: cpu_by_node.values().sum(),
                cpu_by_node,
            });
        }
        rows
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn own_process_uses_cpu() {
        // Busy until the reading rises (on a loaded machine the wall time this takes varies).
        let before = process_cpu_seconds(std::process::id()).expect("own /proc stat");
        let mut x = 0u64;
        let started = std::time::Instant::now();
        let mut after = before;
        while after - before < 0.05 && started.elapsed().as_secs() < 30 {
            for _ in 0..1_000_000 {
                x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
            }
            after = process_cpu_seconds(std::process::id()).unwrap();
        }
        std::hint::black_box(x);
        assert!(after - before >= 0.05, "{before} -> {after} after 30 s of computing");
        assert_eq!(process_cpu_seconds(u32::MAX), None);
    }

    #[test]
    fn phases_take_the_cpu_between_their_starts() {
        let mut t = CpuTimeline::default();
        let m = |a: f64, b: f64| BTreeMap::from([("learner".into(), a), ("pong_sim".into(), b)]);
        t.record(10.0, m(0.0, 0.0));
        t.record(11.0, m(1.0, 0.5));
        t.record(12.0, m(1.5, 2.5));
        t.record(13.0, m(4.0, 2.5));
        let starts =
            vec![("reinforce".into(), 10.0), ("dagger".into(), 11.0), ("done".into(), 13.0)];
        let rows = t.by_phase(&starts, 13.0);
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0].phase, "reinforce");
        assert_eq!(rows[0].cpu_by_node["pong_sim"], 0.5);
        assert_eq!(rows[1].cpu_seconds, 3.0 + 2.0);
        assert_eq!(rows[1].wall_seconds, 2.0);
    }
}
