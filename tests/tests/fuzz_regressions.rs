//! The inputs the fuzzers found (`fuzz/regressions/<target>/`), replayed through the checks of
//! the fuzz targets: each once aborted or panicked a decoder and must now be handled. Finding no
//! input at all fails the test, so a moved folder cannot make it pass silently.

use std::path::Path;

use fmrl_e2e::fuzz_checks::TARGETS;

#[test]
fn every_input_the_fuzzers_found_is_now_handled() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz/regressions");
    let mut replayed = 0;
    for (name, check) in TARGETS {
        let dir = root.join(name);
        let Ok(entries) = std::fs::read_dir(&dir) else { continue };
        for entry in entries {
            let path = entry.unwrap().path();
            let bytes = std::fs::read(&path).unwrap();
            println!("{name}: {} ({} bytes)", path.display(), bytes.len());
            check(&bytes);
            replayed += 1;
        }
    }
    assert!(replayed > 0, "no regression input under {}", root.display());
}
