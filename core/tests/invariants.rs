//! ARCHITECTURE.md's first invariant, checked: `core` never touches DDS. Its dependencies (the
//! manifest's own and, through `cargo metadata`, every crate they pull in) include neither
//! ros2-client, RustDDS nor tokio.

use std::process::Command;

const NETWORK_CRATES: [&str; 3] = ["ros2-client", "rustdds", "tokio"];

#[test]
fn core_depends_on_no_dds_or_async_runtime() {
    let manifest = concat!(env!("CARGO_MANIFEST_DIR"), "/Cargo.toml");
    let out = Command::new(env!("CARGO"))
        .args(["tree", "--manifest-path", manifest, "-p", "fmrl-core", "-e", "normal"])
        .args(["--prefix", "none", "--offline", "--locked"])
        .output()
        .expect("cargo runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let tree = String::from_utf8(out.stdout).unwrap();
    assert!(tree.lines().any(|l| l.starts_with("z3 ")), "the tree lists core's crates:\n{tree}");
    for krate in NETWORK_CRATES {
        let found: Vec<&str> =
            tree.lines().filter(|l| l.starts_with(&format!("{krate} "))).collect();
        assert!(found.is_empty(), "core pulls in {krate}: {found:?}");
    }
}
