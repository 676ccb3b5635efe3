//! `livehps decode` as a user runs it: the bundled capture, JSON output, the XYZ dump, and
//! clear one-line errors for bad input.

use std::path::PathBuf;
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn livehps() -> Command {
    Command::new(env!("CARGO_BIN_EXE_livehps"))
}

#[test]
fn decodes_the_bundled_capture_as_json_with_an_xyz_dump() {
    let out_dir = root().join("target/test-cli-decode");
    std::fs::create_dir_all(&out_dir).unwrap();
    let xyz = out_dir.join("xyz.npy");
    let out = livehps()
        .arg("decode")
        .arg(root().join("data/demo/os1-128_rng15_1024x10.pcap"))
        .arg("--json")
        .arg("--xyz-out")
        .arg(&xyz)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 4, "three scans and the totals:\n{text}");
    for (k, l) in lines[..3].iter().enumerate() {
        assert_eq!(l["frame_id"], 1795 + k as u64);
        assert_eq!(l["complete"], true);
        assert_eq!(l["valid_columns"], 1024);
    }
    assert_eq!(
        lines[0]["valid_points"], 107647,
        "the SDK's count for this scan"
    );
    let totals = &lines[3]["totals"];
    assert_eq!(totals["sensors"][0]["stats"]["accepted_lidar"], 192);
    assert_eq!(totals["sensors"][0]["stats"]["accepted_imu"], 30);
    assert_eq!(totals["routing"]["foreign"], 0);

    let arr = livehps::npy::NpyArray::parse(&std::fs::read(&xyz).unwrap()).unwrap();
    assert_eq!(arr.shape, vec![3, 128, 1024, 3]);
    let v = arr.to_f32();
    let nonzero = v.chunks(3).filter(|p| p.iter().any(|c| *c != 0.0)).count();
    assert_eq!(
        nonzero,
        107647
            + lines[1]["valid_points"].as_u64().unwrap() as usize
            + lines[2]["valid_points"].as_u64().unwrap() as usize
    );
    assert!(v.iter().all(|c| c.is_finite() && c.abs() < 600.0));
}

#[test]
fn bad_input_gets_one_clear_line_and_a_failure_code() {
    let dir = root().join("target/test-cli-decode");
    std::fs::create_dir_all(&dir).unwrap();
    // A capture without metadata next to it.
    let lonely = dir.join("lonely.pcap");
    std::fs::copy(root().join("data/demo/os1-128_rng15_1024x10.pcap"), &lonely).unwrap();
    let out = livehps().arg("decode").arg(&lonely).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("lonely.json") && err.contains("metadata"),
        "{err}"
    );
    // Not a capture at all.
    let junk = dir.join("junk.pcap");
    std::fs::write(&junk, b"this is not a pcap file").unwrap();
    std::fs::write(
        dir.join("junk.json"),
        std::fs::read(root().join("data/demo/os1-128_rng15_1024x10.json")).unwrap(),
    )
    .unwrap();
    let out = livehps().arg("decode").arg(&junk).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("junk.pcap"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    // Metadata with a bad field.
    let bad = dir.join("bad.json");
    std::fs::write(
        &bad,
        r#"{"beam_altitude_angles": [1, 2], "beam_azimuth_angles": [1]}"#,
    )
    .unwrap();
    let out = livehps()
        .arg("decode")
        .arg(root().join("data/demo/os1-128_rng15_1024x10.pcap"))
        .arg("--meta")
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad.json") && err.contains("beam_azimuth_angles"),
        "{err}"
    );
}
