//! Probe.
use fmrl_core::{
    controllers::PolicyController, dagger::*, eval::evaluate, policy::Policy, pong::PongConfig,
    seeds::*,
};
fn main() {
    let path = std::env::args().nth(1).unwrap();
    let init = Policy::load(std::path::Path::new(&path)).unwrap();
    let pong = PongConfig::default();
    let mut config = DaggerConfig::default();
    if let Some(e) = std::env::args().nth(2) {
        config.fit.epochs = e.parse().unwrap();
    }
    if let Some(e) = std::env::args().nth(3) {
        config.failures_per_iteration = e.parse().unwrap();
    }
    let t = std::time::Instant::now();
    let out = train(&pong, &config, init, &mut |r| {
        println!("it {:>2} serves {:>6} fail {:>3} unav {:>2} +{:>4} D={:>5} diag_steps {:>8} smt {:>6} val_miss {:>5} {} t={:.1}",
            r.iteration, r.serves, r.failures, r.unavoidable, r.labels_added, r.labels_total, r.diagnosis.sim_steps, r.diagnosis.smt_checks, r.validation_misses, if r.best {"*"} else {""}, t.elapsed().as_secs_f64());
    }).unwrap();
    let held = evaluate(
        &pong,
        &mut PolicyController::new(&out.policy),
        SeedStream::new(HELD_OUT_SEED, Purpose::Evaluation),
        10000,
    )
    .unwrap();
    println!("stop {:?} totals {:?} held-out misses {}", out.stop, out.totals, held.misses);
}
