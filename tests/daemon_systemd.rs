//! systemd/livehps.service passes `systemd-analyze verify` (skipped where systemd-analyze is
//! not installed) and keeps the properties the daemon relies on.

use std::path::PathBuf;
use std::process::Command;

fn unit() -> String {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("systemd/livehps.service");
    std::fs::read_to_string(&p).expect("systemd/livehps.service")
}

#[test]
fn unit_has_notify_watchdog_restart_and_hardening() {
    let u = unit();
    for line in [
        "Type=notify",
        "WatchdogSec=",
        "Restart=on-failure",
        "ExecReload=/bin/kill -HUP $MAINPID",
        "NoNewPrivileges=yes",
        "ProtectSystem=strict",
        "RestrictAddressFamilies=AF_INET AF_INET6 AF_UNIX AF_NETLINK",
        "CapabilityBoundingSet=",
        "User=livehps",
        "ReadWritePaths=/dev/shm /tmp",
    ] {
        assert!(
            u.lines().any(|l| l.starts_with(line)),
            "livehps.service lacks {line:?}"
        );
    }
    let sysctl = std::fs::read_to_string(
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("systemd/99-livehps.conf"),
    )
    .expect("sysctl drop-in");
    let max: u64 = sysctl
        .lines()
        .find_map(|l| l.strip_prefix("net.core.rmem_max = "))
        .and_then(|v| v.trim().parse().ok())
        .expect("net.core.rmem_max in 99-livehps.conf");
    // The example config asks for 8 MiB; the cap must allow it.
    assert!(
        max >= 8 << 20,
        "rmem_max {max} below the default recv_buffer_bytes"
    );
}

#[test]
fn unit_passes_systemd_analyze_verify() {
    if Command::new("systemd-analyze")
        .arg("--version")
        .output()
        .is_err()
    {
        eprintln!("skipped: systemd-analyze not installed");
        return;
    }
    // verify checks that ExecStart's binary exists: point it at the one cargo built.
    let dir = std::env::temp_dir().join(format!("livehps-unit-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("livehps.service");
    std::fs::write(
        &path,
        unit().replace("/usr/local/bin/livehps", env!("CARGO_BIN_EXE_livehps")),
    )
    .unwrap();
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .arg(&path)
        .output()
        .expect("run systemd-analyze");
    let _ = std::fs::remove_dir_all(&dir);
    let text =
        String::from_utf8_lossy(&out.stderr).to_string() + &String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "systemd-analyze verify failed:\n{text}"
    );
    // verify reports unknown keys and bad values as warnings with exit 0 on some versions.
    let ours: Vec<&str> = text
        .lines()
        .filter(|l| l.contains("livehps.service"))
        .collect();
    assert!(
        ours.is_empty(),
        "systemd-analyze verify complained:\n{}",
        ours.join("\n")
    );
}
