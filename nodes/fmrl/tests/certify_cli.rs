//! `fmrl certify` and `fmrl certify check` as users run them: a certificate of the oracle over
//! a region of the serve space is written, summarised in JSON, drawn as a map, accepted by the
//! independent checker, and refused once tampered with; bad arguments exit non-zero.

mod common;
use common::{assert_one_line_error, error_line, fmrl, json};

const REGION: &str = "0.4,-0.0005,-0.0151,0.3,0.41,0.0005,-0.015,0.6";

#[test]
fn a_certificate_is_written_checked_and_refused_when_tampered() {
    let dir = tempfile::tempdir().unwrap();
    let cert = dir.path().join("oracle.jsonl");
    let map = dir.path().join("map");
    let cert_str = cert.to_str().unwrap();
    let summary = json(&fmrl(&[
        "certify",
        "--controller",
        "oracle",
        "--region",
        REGION,
        "--out",
        cert_str,
        "--plot",
        map.to_str().unwrap(),
        "--json",
    ]));
    for key in ["boxes", "certified_fraction", "failing", "open_fraction", "seconds"] {
        assert!(summary.get(key).is_some(), "{key} in {summary}");
    }
    let boxes = summary["boxes"].as_u64().unwrap();
    let parts = ["certified", "failing", "open"].map(|k| summary[k].as_u64().unwrap());
    assert_eq!(parts.iter().sum::<u64>(), boxes, "{summary}");
    let fractions = ["certified_fraction", "failing_fraction", "open_fraction"]
        .map(|k| summary[k].as_f64().unwrap());
    assert!((fractions.iter().sum::<f64>() - 1.0).abs() < 1e-9, "{summary}");
    assert_eq!(parts[0], boxes, "the oracle returns every serve here: {summary}");
    assert!((fractions[0] - 1.0).abs() < 1e-9, "{summary}");
    assert!(map.with_extension("png").exists() && map.with_extension("svg").exists());
    let text = std::fs::read_to_string(&cert).unwrap();
    assert_eq!(text.lines().count() as u64, boxes + 1, "a header and one line per box");

    let report = json(&fmrl(&["certify", "check", cert_str, "--controller", "oracle", "--json"]));
    assert_eq!(report["certified"].as_u64().unwrap(), parts[0]);

    // --fail-on: a covering certificate passes.
    let covering = dir.path().join("covering.jsonl");
    let out = fmrl(&[
        "certify",
        "--controller",
        "oracle",
        "--region",
        REGION,
        "--out",
        covering.to_str().unwrap(),
        "--json",
        "--fail-on",
        "failing,open",
    ]);
    let covered = json(&out);
    assert_eq!(covered["certified"], covered["boxes"], "{covered}");

    // One certified box relabelled open, the totals left as they were: refused.
    let tampered = dir.path().join("tampered.jsonl");
    let once = text.replacen("\"status\":\"certified\"", "\"status\":\"open\"", 1);
    std::fs::write(&tampered, once).unwrap();
    let out = fmrl(&["certify", "check", tampered.to_str().unwrap(), "--controller", "oracle"]);
    assert!(error_line(&out).contains("rejected"));
    // The wrong subject: a policy file instead of the oracle.
    let policy = dir.path().join("p.fmrlpol");
    json(&fmrl(&[
        "train",
        "reinforce",
        "--steps",
        "2000",
        "--out",
        policy.to_str().unwrap(),
        "--json",
    ]));
    let out = fmrl(&["certify", "check", cert_str, "--policy", policy.to_str().unwrap()]);
    assert!(error_line(&out).contains("not for the policy"));

    // A poor policy's certificate, cut short, has failing or open boxes: --fail-on fails,
    // after writing the certificate and printing its summary.
    let cut = dir.path().join("cut.jsonl");
    let out = fmrl(&[
        "certify",
        "--policy",
        policy.to_str().unwrap(),
        "--region",
        REGION,
        "--time-limit",
        "0.5",
        "--out",
        cut.to_str().unwrap(),
        "--json",
        "--fail-on",
        "failing,open",
    ]);
    let printed: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let undecided = printed["failing"].as_u64().unwrap() + printed["open"].as_u64().unwrap();
    assert!(undecided > 0, "{printed}");
    assert!(cut.exists(), "the certificate is written before the run fails");
    let line = error_line(&out);
    assert_eq!(out.status.code(), Some(1), "{line}");
    assert!(line.contains(" boxes (") && line.contains("--fail-on"), "{line}");

    // Both proof methods certify the region; the header names the one used and the checker
    // re-proves each by it.
    for method in ["relational", "interval"] {
        let path = dir.path().join(format!("{method}.jsonl"));
        let path_str = path.to_str().unwrap();
        let summary = json(&fmrl(&[
            "certify",
            "--controller",
            "oracle",
            "--region",
            REGION,
            "--method",
            method,
            "--out",
            path_str,
            "--json",
        ]));
        assert_eq!(summary["certified"], summary["boxes"], "{method}: {summary}");
        let fraction = summary["certified_fraction"].as_f64().unwrap();
        assert!((fraction - 1.0).abs() < 1e-9, "{method}: {summary}");
        let header: serde_json::Value =
            serde_json::from_str(std::fs::read_to_string(&path).unwrap().lines().next().unwrap())
                .unwrap();
        let relational = header["method"]["options"]["relational"].as_bool().unwrap();
        assert_eq!(relational, method == "relational", "{header}");
        json(&fmrl(&["certify", "check", path_str, "--controller", "oracle", "--json"]));
    }
}

#[test]
fn bad_arguments_get_one_error_line() {
    let region7 = "0.4,-0.0005,-0.0151,0.3,0.41,0.0005,-0.015";
    assert_one_line_error(
        &fmrl(&["certify", "--controller", "oracle", "--region", region7, "--out", "/dev/null"]),
        "8 numbers",
    );
    assert_one_line_error(
        &fmrl(&["certify", "--controller", "oracle", "--time-limit", "-1"]),
        "seconds",
    );
    assert_one_line_error(
        &fmrl(&[
            "certify",
            "--controller",
            "oracle",
            "--region",
            "0,0,0,0,1,1,1,1",
            "--out",
            "/dev/null",
        ]),
        "inside the serve space",
    );
    assert_one_line_error(
        &fmrl(&["certify", "check", "/nonexistent.jsonl", "--controller", "oracle"]),
        "cannot open",
    );
    assert_one_line_error(&fmrl(&["certify"]), "--policy");
    assert_one_line_error(
        &fmrl(&["certify", "--controller", "oracle", "--method", "guess"]),
        "relational",
    );
}
