//! BENCHMARKS.md from a bench report: every figure comes from the run, nothing typed by hand.

use std::fmt::Write as _;

use super::Report;

fn rate(v: f64) -> String {
    if v >= 1e6 {
        format!("{:.2} M/s", v / 1e6)
    } else if v >= 1e3 {
        format!("{:.1} k/s", v / 1e3)
    } else {
        format!("{v:.0} /s")
    }
}

/// The report as Markdown.
pub fn render(r: &Report) -> String {
    let mut md = String::new();
    let w = &mut md;
    let _ = writeln!(w, "# Benchmarks\n");
    let _ = writeln!(
        w,
        "Written by `{}` on {}; do not edit by hand. Re-run with `scripts/bench.sh` (installs \
         ddsperf, builds the release binaries, runs `fmrl bench`). The machine is shared and \
         noisy: compare the ratios, which are measured side by side in one run.{}\n",
        r.command,
        r.measured_at,
        if r.quick { " **Quick run (--quick): smoke figures, not for quoting.**" } else { "" }
    );
    let _ = writeln!(w, "- Machine: {}", r.machine);
    let versions: Vec<String> = r.versions.iter().map(|(k, v)| format!("{k} {v}")).collect();
    let _ = writeln!(w, "- Versions: {}\n", versions.join(", "));

    let _ = writeln!(w, "## Targets\n\n| what | goal | this run | |\n|---|---|---|---|");
    for t in &r.targets {
        let _ = writeln!(
            w,
            "| {} | {} | {} | {} |",
            t.what,
            t.goal,
            t.measured,
            if t.met { "met" } else { "**missed**" }
        );
    }
    let _ = writeln!(
        w,
        "\nWhere a target is missed, docs/PERFORMANCE.md has the profile and what lies where.\n"
    );

    if let Some(c) = &r.compute {
        let _ = writeln!(w, "## Compute (one core)\n");
        let _ = writeln!(w, "| path | rate | reference |\n|---|---:|---|");
        let _ = writeln!(
            w,
            "| FMA peak ({}; 256 independent accumulators) | {:.1} GFLOP/s | the machine's limit |",
            c.isa, c.peak_gflops
        );
        let _ = writeln!(w, "| simulator, one game | {} ticks | |", rate(c.sim_single_ticks_per_s));
        let _ = writeln!(
            w,
            "| simulator, batch of 256 | {} ticks | {:.2}x one game |",
            rate(c.sim_batch_ticks_per_s),
            c.sim_batch_ticks_per_s / c.sim_single_ticks_per_s
        );
        let _ = writeln!(
            w,
            "| forward pass, one input at a time | {} passes | {:.1} GFLOP/s, {:.0}% of peak |",
            rate(c.forward_single_per_s),
            c.forward_single_per_s * c.forward_flops as f64 / 1e9,
            100.0 * c.forward_single_per_s * c.forward_flops as f64 / 1e9 / c.peak_gflops
        );
        let _ = writeln!(
            w,
            "| forward pass, batch of 256 | {} passes | {:.1} GFLOP/s, {:.0}% of peak |",
            rate(c.forward_batch_per_s),
            c.forward_batch_gflops,
            100.0 * c.forward_batch_of_peak
        );
        for l in &c.layers {
            let _ = writeln!(
                w,
                "| the {}x{} layer alone, batch of 256 ({:.0}% of the FLOPs) | {:.2} us a batch | {:.0}% of peak |",
                l.inputs,
                l.outputs,
                100.0 * l.share_of_flops,
                l.us_per_batch,
                100.0 * l.of_peak
            );
        }
        let _ = writeln!(
            w,
            "\nA forward pass of the 5-32-32-3 network is {} FLOPs (two per parameter: a multiply-add per weight, the biases counted alike).\n",
            c.forward_flops
        );
    }

    if let Some(d) = &r.dds {
        let _ = writeln!(w, "## DDS: pong_sim and policy_actor as two processes\n");
        let _ = writeln!(
            w,
            "| games per batch | pong_sim waits | steps/s over DDS | same work in one process | ratio | round trip p50 | p99 | CPU ms per 1000 steps |\n|---:|---|---:|---:|---:|---:|---:|---:|"
        );
        let spin = format!("busy, up to {} us (`spin_wait_us`)", d.spin_wait_us);
        let rows = d
            .runs
            .iter()
            .map(|x| (x, "asleep (default)"))
            .chain(d.spinning.iter().map(|x| (x, spin.as_str())));
        for (x, waits) in rows {
            let _ = writeln!(
                w,
                "| {} | {waits} | {} | {} | {:.1}% | {} us | {} us | {:.1} |",
                x.envs,
                rate(x.dds_steps_per_s),
                rate(x.in_process_steps_per_s),
                100.0 * x.ratio,
                x.round_trip_us.p50,
                x.round_trip_us.p99,
                x.cpu_ms_per_1000_steps
            );
        }
        let _ = writeln!(w, "\nThe round trip is pong_sim's: from publishing a state batch to accepting its action batch ({} batches at the largest size). \"Same work in one process\" is the actor's batched greedy forward pass and the simulator's batch step, without DDS. With `spin_wait_us`, pong_sim polls for the answer instead of sleeping until RustDDS wakes it: a shorter round trip where a core is free, for that core's time (the CPU column).\n", d.runs.last().map_or(0, |x| x.round_trip_us.samples));
        if let (Some(big), Ok(perf)) = (d.runs.last(), &d.ddsperf) {
            if let Some(p) = perf.iter().find(|p| p.envs == big.envs) {
                // One round trip per step caps the ratio, whatever the DDS: in-process time per
                // batch over that plus the reference round trip.
                let batch_us = 1e6 * big.envs as f64 / big.in_process_steps_per_s;
                let _ = writeln!(
                    w,
                    "A batch of {} takes {:.1} us in one process. With one round trip per step, even ddsperf's {:.1} us round trip for a message of that size would cap the DDS pipeline at {:.0}% of in-process.\n",
                    big.envs,
                    batch_us,
                    p.p50_us,
                    100.0 * batch_us / (batch_us + p.p50_us)
                );
            }
        }
        if let Some(big) = d.runs.last() {
            // CPU per step caps throughput however many batches are in flight.
            let cores = std::thread::available_parallelism().map_or(1, |n| n.get()) as f64;
            let cap = cores * 1e6 / big.cpu_ms_per_1000_steps.max(1e-9);
            let _ = writeln!(
                w,
                "pong_sim and policy_actor together spend {:.2} CPU ms per 1000 steps at {} games, most of it in the DDS (in one process the same steps take {:.3} ms). With {} cores that caps the DDS pipeline at {:.2} M steps/s, {:.0}% of in-process, however many batches were in flight.\n",
                big.cpu_ms_per_1000_steps,
                big.envs,
                1e3 * 1e3 / big.in_process_steps_per_s,
                cores,
                cap / 1e6,
                100.0 * cap / big.in_process_steps_per_s
            );
        }
        match &d.ddsperf {
            Ok(perf) => {
                let _ = writeln!(w, "Reference, Cyclone DDS `ddsperf ping` / `ddsperf pong` (two processes, reliable, same machine, same run):\n");
                let _ = writeln!(w, "| payload | as a batch of | round trip p50 | p99 | round trips |\n|---:|---:|---:|---:|---:|");
                for p in perf {
                    let _ = writeln!(
                        w,
                        "| {} B | {} | {:.1} us | {:.1} us | {} |",
                        p.bytes, p.envs, p.p50_us, p.p99_us, p.round_trips
                    );
                }
                let _ = writeln!(w);
            }
            Err(e) => {
                let _ = writeln!(w, "Reference ddsperf: **not measured**: {e}\n");
            }
        }
    }

    if let Some(p) = &r.python {
        let _ = writeln!(w, "## Python: the vector environment against the batch simulator\n");
        let _ = writeln!(
            w,
            "| games per step | Rust `PongBatch` | `fmrl.make_vector_env` from Python {} (Gymnasium {}) | Python / Rust |\n|---:|---:|---:|---:|\n| {} | {} steps | {} steps | {:.1}% |\n",
            p.python,
            p.gymnasium,
            p.envs,
            rate(p.rust_steps_per_s),
            rate(p.python_steps_per_s),
            100.0 * p.ratio
        );
        let _ = writeln!(w, "Random actions in both; each step also resets the games whose serve ended on the previous step (Gymnasium's next-step autoreset) and writes every observation. The Rust rate is the mean of a run before and one after Python's.\n");
    }

    if let Some(sec) = &r.security {
        let _ = writeln!(w, "## DDS Security: the pair secured against plain\n");
        let _ = writeln!(
            w,
            "| games per batch | steps/s plain | secured | ratio | round trip p50 plain | secured | p99 plain | secured | start to first answer plain | secured |\n|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
        );
        for x in &sec.runs {
            let _ = writeln!(
                w,
                "| {} | {} | {} | {:.1}% | {} us | {} us | {} us | {} us | {:.2} s | {:.2} s |",
                x.envs,
                rate(x.plain_steps_per_s),
                rate(x.secured_steps_per_s),
                100.0 * x.ratio,
                x.plain_round_trip_us.p50,
                x.secured_round_trip_us.p50,
                x.plain_round_trip_us.p99,
                x.secured_round_trip_us.p99,
                x.plain_setup_s,
                x.secured_setup_s
            );
        }
        let _ = writeln!(w, "\npong_sim and policy_actor laid out as `fmrl launch` lays out a pair, each run twice in the same bench: plain, then with every node in its own enclave of a keystore made for the run (authentication, access control, every submessage encrypted and signed; docs/SECURITY.md). \"Start to first answer\" is from starting both processes to pong_sim's first answered batch: discovery, and under security the handshakes and key exchange.\n");
        let rec = &sec.recorder;
        let _ = writeln!(
            w,
            "| recorder, {} serves at 256 games per batch | plain | secured | secured / plain |\n|---|---:|---:|---:|\n| messages/s recorded | {} | {} | {:.1}% |\n| recorder CPU, share of one core | {:.3} | {:.3} | {:.1}% |\n| serves not in the bag | {} | {} | |\n",
            rec.serves,
            rate(rec.plain_messages_per_s),
            rate(rec.secured_messages_per_s),
            100.0 * rec.secured_messages_per_s / rec.plain_messages_per_s.max(1e-9),
            rec.plain_cpu_of_one_core,
            rec.secured_cpu_of_one_core,
            100.0 * rec.cpu_ratio,
            rec.plain_dropped,
            rec.secured_dropped
        );
        let _ = writeln!(w, "The recorder takes the pair's trajectories while pong_sim plays, plain and then with the recorder, simulator and actor each in its enclave; its CPU is read over the simulator's play time.\n");
    }

    if let Some(c) = &r.certify {
        let _ = writeln!(w, "## Certifier\n");
        let _ = writeln!(
            w,
            "`fmrl certify` on the region x0, vx, vy, p0 from {:?} to {:?}, each run stopped after at most {:.0} s; then {} over all of S for {:.0} s.\n",
            c.region[0], c.region[1], c.region_limit_seconds, c.whole.subject, c.whole_limit_seconds
        );
        let _ = writeln!(w, "| subject | method | threads | seconds | boxes | bound passes | decided | certified | failing | open |\n|---|---|---:|---:|---:|---:|---:|---:|---:|---:|");
        for run in c.runs.iter().chain(std::iter::once(&c.whole)) {
            let _ = writeln!(
                w,
                "| {} | {} | {} | {:.1} | {} | {} | {:.3e} | {:.3e} | {:.3e} | {:.3e} |",
                run.subject,
                run.method,
                run.threads,
                run.seconds,
                rate(run.boxes_per_s),
                rate(run.bound_passes_per_s),
                run.decided_fraction,
                run.certified_fraction,
                run.failing_fraction,
                run.open_fraction
            );
        }
        let _ =
            writeln!(w, "\nThe last row is all of S; the others are fractions of the region.\n");
    }

    if let Some(v) = &r.verifier {
        let _ = writeln!(w, "## Verifier\n");
        let _ = writeln!(w, "The trained policy and its D of {} pairs, box radius {}; the full verifier on {} threads.\n", v.queries, v.eta, v.threads);
        let _ = writeln!(w, "| configuration | queries | robust | genuine | benign | float artefacts | unknown | median | p95 |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|");
        let row = |w: &mut String,
                   name: &str,
                   s: &fmrl_core::verify::VerifySummary,
                   t: &crate::commands::verify::Timing| {
            let _ = writeln!(
                w,
                "| {name} | {} | {} | {} | {} | {} | {} | {:.3} ms | {:.3} ms |",
                s.queries,
                s.robust_by_bounds + s.robust_by_smt,
                s.genuine,
                s.benign,
                s.float_artifacts,
                s.unknown,
                1e3 * t.median_seconds,
                1e3 * t.p95_seconds
            );
        };
        row(w, "full verifier (bounds, attack, tightened Z3), all of D", &v.full, &v.full_timing);
        for s in &v.sample {
            row(w, &format!("{}, sample", s.config), &s.summary, &s.timing);
        }
        let _ = writeln!(w, "\nAll of D took {:.1} s wall. The sample is {} evenly spaced pairs, Z3 limited to {} ms a query.\n", v.full_wall_seconds, v.sample.first().map_or(0, |s| s.summary.queries), v.sample_timeout_ms);
    }

    if let Some(rec) = &r.recorder {
        let _ = writeln!(w, "## Recorder\n");
        let _ = writeln!(w, "pong_sim and policy_actor with {} games per batch (the pipeline's full rate) while a recorder process writes every trajectory (zstd chunks), with ROS 2's default discovery range. A message is a TrajectoryBatch: the serves pong_sim finished in one `trajectory_batch_ms` ({} ms), split into samples that fit one Ethernet datagram ({} bytes at most). {} messages held {} serves, {:.1} a message.\n", rec.envs, rec.trajectory_batch_ms, fmrl_node::topics::MAX_BATCHED_SAMPLE_BYTES, rec.recorded_messages, rec.recorded, rec.recorded as f64 / rec.recorded_messages.max(1) as f64);
        let _ = writeln!(w, "| writer | messages/s | MB/s | CPU, share of one core | dropped |\n|---|---:|---:|---:|---:|");
        let _ = writeln!(
            w,
            "| recorder node (DDS in, MCAP out) | {:.0} | {:.2} | {:.1}% | {} of {} serves |",
            rec.messages_per_s,
            rec.mb_per_s,
            100.0 * rec.cpu_of_one_core,
            rec.dropped,
            rec.published
        );
        let _ = writeln!(
            w,
            "| the same recorder, pong_sim publishing a TrajectoryBatch every step (`trajectory_batch_ms:=0`) | {:.0} | | {:.1}% | {} of {} serves |",
            rec.per_step_messages_per_s,
            100.0 * rec.per_step_cpu_of_one_core,
            rec.per_step_dropped,
            rec.published
        );
        let _ = writeln!(
            w,
            "| the same recorder, all three processes with `ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST` (a sample may fill a loopback datagram: a whole 10 ms batch) | {:.0} | {:.2} | {:.1}% | {} of {} serves |",
            rec.localhost_messages_per_s,
            rec.localhost_mb_per_s,
            100.0 * rec.localhost_cpu_of_one_core,
            rec.localhost_dropped,
            rec.published
        );
        let _ = writeln!(w, "| `mcap` crate alone, same messages, flat out | {:.0} | {:.2} | {:.1}% at the recorder's rate | |", rec.raw_mcap_messages_per_s, rec.raw_mcap_mb_per_s, 100.0 * rec.raw_mcap_cpu_of_one_core);
        match &rec.ddsperf_subscriber {
            Ok(d) => {
                let _ = writeln!(
                    w,
                    "| reference: Cyclone DDS `ddsperf sub` receiving `ddsperf pub` at {} samples/s of {} B (DDS only, no writing) | {} received, {} lost | | {:.1}% | |",
                    d.rate, d.bytes, d.received, d.lost, 100.0 * d.cpu_of_one_core
                );
            }
            Err(e) => {
                let _ = writeln!(w, "| reference ddsperf sub: not measured: {e} | | | | |");
            }
        }
        let _ = writeln!(
            w,
            "\nThe bag: {:.2} MB on disk for {} messages.\n",
            rec.bag_bytes as f64 / 1e6,
            rec.recorded_messages
        );
    }

    if let Some(p) = &r.pipeline {
        let _ = writeln!(w, "## The whole pipeline\n");
        let _ = writeln!(
            w,
            "`{}`: {:.0} s wall, {} misses of the final policy on the held-out serves.\n",
            p.command, p.wall_seconds, p.held_out_misses
        );
        if let (Some(c), Some(o)) = (p.certified_fraction, p.open_fraction) {
            let _ = writeln!(
                w,
                "Its certificate: {c:.4} of S certified, {} failing boxes, {o:.4} open; the checker: {}.\n",
                p.failing.unwrap_or(0),
                p.checker.as_deref().unwrap_or("not run")
            );
        }
        let _ = writeln!(w, "| phase | wall | CPU, all nodes | learner | pong_sim | policy_actor | diagnosers | verifiers | recorder |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|");
        for ph in p.phases.as_array().into_iter().flatten() {
            let cpu = |k: &str| {
                ph["cpu_by_node"][k].as_f64().map_or("–".into(), |v| format!("{v:.1} s"))
            };
            let _ = writeln!(
                w,
                "| {} | {:.1} s | {:.1} s | {} | {} | {} | {} | {} | {} |",
                ph["phase"].as_str().unwrap_or("?"),
                ph["wall_seconds"].as_f64().unwrap_or(f64::NAN),
                ph["cpu_seconds"].as_f64().unwrap_or(f64::NAN),
                cpu("learner"),
                cpu("pong_sim"),
                cpu("policy_actor"),
                cpu("diagnoser"),
                cpu("verifier"),
                cpu("recorder")
            );
        }
        let phased: f64 = p
            .phases
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|ph| ph["wall_seconds"].as_f64())
            .sum();
        let _ = writeln!(w, "\nCPU is sampled from /proc every 200 ms by the launcher and split at the learner's phase changes; 2 cores give at most 2 CPU seconds per wall second. The phases take {phased:.1} s of the {:.1} s wall; the other {:.1} s are discovery, the checker's re-proof of the certificate and the held-out evaluation.\n", p.wall_seconds, p.wall_seconds - phased);
        in_process(w, p, phased);
    }

    if let Some(v) = &r.verifiers {
        let _ = writeln!(w, "## Certification by verifier processes\n");
        let _ = writeln!(w, "A certify-only launch (`fmrl launch --only learner,verifier --set learner:certify_only=true`, recording off): the learner hands out boxes of the trained policy's region x0, vx, vy, p0 from {:?} to {:?} (the certifier section's) over DDS, and each verifier process proves them on one thread. Beside it, `fmrl certify --region` on the same region in one process. Every run stops at {:.0} s at most; the machine has {} cores, the most a speed-up can reach.\n", v.region[0], v.region[1], v.budget_seconds, v.cores);
        let _ = writeln!(w, "| setup | threads | seconds | decided | boxes tried | bound passes | speed-up over one in-process thread | checker |\n|---|---:|---:|---:|---:|---:|---:|---|");
        for run in &v.runs {
            let _ = writeln!(
                w,
                "| {} | {} | {:.1} | {:.6} | {} | {} | {:.2}x | {} |",
                run.setup,
                run.threads,
                run.seconds,
                run.decided_fraction,
                run.boxes_tried,
                rate(run.bound_passes_per_s),
                run.speedup,
                run.checker.as_deref().unwrap_or("–")
            );
        }
        let _ = writeln!(w, "\nThe speed-up is the region's volume decided per second over that of one in-process thread; a launch's seconds are its certification stage's, from the learner's report (start-up and the checker excluded), its bound passes summed over the verifiers.\n");
    }
    md
}

/// The launch beside its learner parameters run in one process.
fn in_process(w: &mut String, p: &super::pipeline::Pipeline, phased: f64) {
    let q = &p.in_process;
    let launched = |phase: &str| -> f64 {
        p.phases
            .as_array()
            .into_iter()
            .flatten()
            .filter(|ph| ph["phase"] == phase)
            .filter_map(|ph| ph["wall_seconds"].as_f64())
            .sum()
    };
    let alone = |phase: &str| -> f64 {
        q.phases.iter().filter(|ph| ph.phase == phase).map(|ph| ph.seconds).sum()
    };
    let _ = writeln!(w, "### The same work in one process\n");
    let _ = writeln!(w, "The launch's learner parameters (from its report.json) run in this process through the core functions, phase after phase, certifying on every core (`fmrl_core::pipeline::sequential`). A certification with failing boxes sends DAgger on for one iteration, in both. In one process: {} REINFORCE ticks, {} DAgger iterations (the first run stopped: {:?}), {} labels, {} refits by Algorithm 3, {} certifications. The launch: {} DAgger iterations, {} certifications. Each row sums a phase over its repetitions.\n", q.reinforce_steps, q.dagger_iterations, q.dagger_stop, q.labels, q.repairs, q.certifications, p.dagger_iterations, p.certifications);
    let _ = writeln!(w, "| phase | launch | one process | ratio |\n|---|---:|---:|---:|");
    let row = |w: &mut String, name: &str, a: f64, b: f64| {
        let _ = writeln!(w, "| {name} | {a:.1} s | {b:.1} s | {:.2}x |", a / b);
    };
    for phase in ["reinforce", "dagger", "verify", "certify"] {
        row(w, phase, launched(phase), alone(phase));
    }
    row(
        w,
        "checker (launch: with discovery and held-out evaluation)",
        p.wall_seconds - phased,
        alone("check"),
    );
    row(w, "all", p.wall_seconds, q.wall_seconds);
    if let (Some(c), Some(f)) = (&q.counts, &q.fractions) {
        let _ = writeln!(w, "\nIn one process the certificate has {} boxes: {:.4} certified, {} failing boxes, {:.4} open; the checker: {}.\n", c.total(), f.certified, c.failing, f.open, q.checker.as_deref().unwrap_or("not run"));
    } else {
        let _ = writeln!(w);
    }
}
