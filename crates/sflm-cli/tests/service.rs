//! sflm as a service: the systemd unit checked by `systemd-analyze verify`, and the Debian
//! package `scripts/deb` builds from this test's own binary — its files, its conffile, its
//! control fields, and (as root) `dpkg -i` of it on a copy-on-write view of the system
//! (`scripts/deb-install-check`: the user it makes, the conffile kept on removal, gone on a
//! purge). A missing tool or permission skips its check with the reason printed (CI installs
//! the tools and runs as root: `.ci/run`).

use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

use tempfile::TempDir;

/// The workspace's root.
fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// True when `tool` runs; else prints why the check is skipped.
fn have(tool: &str, check: &str) -> bool {
    let ok = Command::new(tool)
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        println!("SKIPPED {check}: {tool} is not installed (apt-get install systemd dpkg)");
    }
    ok
}

#[test]
fn the_unit_passes_systemd_analyze_verify_without_a_warning() {
    if !have("systemd-analyze", "systemd-analyze verify") {
        return;
    }
    let unit = fs::read_to_string(root().join("examples/sflm.service")).unwrap();
    for key in [
        "Restart=on-failure",
        "ExecStart=/usr/bin/sflm run --config /etc/sflm/sprayer.toml",
        "User=sflm",
        "ProtectSystem=strict",
        "StateDirectory=sflm",
        "Nice=-10",
    ] {
        assert!(unit.lines().any(|l| l == key), "the unit has no {key}");
    }
    // verify wants the executable: this test's binary stands in for /usr/bin/sflm.
    let dir = TempDir::new().unwrap();
    let path = dir.path().join("sflm.service");
    fs::write(&path, unit.replace("/usr/bin/sflm", env!("CARGO_BIN_EXE_sflm"))).unwrap();
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .arg(&path)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    if stderr.contains("Failed to initialize") || stderr.contains("not been booted with systemd") {
        println!("SKIPPED systemd-analyze verify: it cannot run in this container: {stderr}");
        return;
    }
    // It reports a bad key or value as a warning and exits 0: any line on stderr fails.
    assert!(out.status.success() && stderr.trim().is_empty(), "{stderr}");
    // And it does catch one (the check can fail).
    fs::write(
        &path,
        fs::read_to_string(&path)
            .unwrap()
            .replace("Restart=on-failure", "Restart=sometimes"),
    )
    .unwrap();
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("sometimes"),
        "a bad value went unnoticed"
    );
}

#[test]
fn the_deb_installs_the_binary_the_unit_and_the_config_as_a_conffile() {
    if !have("dpkg-deb", "the .deb") {
        return;
    }
    let out_dir = TempDir::new().unwrap();
    let built = Command::new(root().join("scripts/deb"))
        .args(["--binary", env!("CARGO_BIN_EXE_sflm"), "--out"])
        .arg(out_dir.path())
        .arg("amd64")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&built.stderr);
    assert!(built.status.success(), "scripts/deb: {stderr}");
    let deb = PathBuf::from(String::from_utf8_lossy(&built.stdout).trim().lines().last().unwrap());
    assert!(
        deb.ends_with(format!("sflm_{}_amd64.deb", env!("CARGO_PKG_VERSION"))),
        "{}",
        deb.display()
    );
    let dpkg_deb = |args: &[&str]| {
        let o = Command::new("dpkg-deb").args(args).arg(&deb).output().unwrap();
        assert!(
            o.status.success(),
            "dpkg-deb {args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let files = dpkg_deb(&["--contents"]);
    for f in [
        "./usr/bin/sflm",
        "./lib/systemd/system/sflm.service",
        "./etc/sflm/sprayer.toml",
        "./usr/share/doc/sflm/README.md",
        "./usr/share/doc/sflm/TRACTOR.md",
        "./usr/share/doc/sflm/copyright",
        "./usr/share/doc/sflm/examples/sprayer.toml",
    ] {
        assert!(
            files.lines().any(|l| l.ends_with(f)),
            "{f} not in the package:\n{files}"
        );
    }
    assert!(
        files
            .lines()
            .any(|l| l.starts_with("-rwxr-xr-x root/root") && l.ends_with("./usr/bin/sflm"))
    );
    let info = dpkg_deb(&["--info"]);
    assert!(info.contains("conffiles"), "{info}");
    for field in [
        "Package: sflm",
        "Architecture: amd64",
        "Depends: libc6 (>= 2.",
        "adduser",
    ] {
        assert!(info.contains(field), "no {field:?} in:\n{info}");
    }
    let conffiles = Command::new("dpkg-deb")
        .arg("--ctrl-tarfile")
        .arg(&deb)
        .output()
        .unwrap()
        .stdout;
    let ctrl = out_dir.path().join("ctrl");
    fs::create_dir(&ctrl).unwrap();
    let mut tar = Command::new("tar")
        .arg("-x")
        .arg("-C")
        .arg(&ctrl)
        .stdin(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::io::Write::write_all(tar.stdin.as_mut().unwrap(), &conffiles).unwrap();
    drop(tar.stdin.take());
    assert!(tar.wait().unwrap().success());
    assert_eq!(
        fs::read_to_string(ctrl.join("conffiles")).unwrap().trim(),
        "/etc/sflm/sprayer.toml"
    );
    // What the package installs runs, and its configuration is the service's, checked.
    let tree = out_dir.path().join("tree");
    let x = Command::new("dpkg-deb")
        .arg("-x")
        .arg(&deb)
        .arg(&tree)
        .status()
        .unwrap();
    assert!(x.success());
    let version = Command::new(tree.join("usr/bin/sflm"))
        .arg("--version")
        .output()
        .unwrap();
    assert!(version.status.success() && String::from_utf8_lossy(&version.stdout).contains("sflm"));
    let config = fs::read_to_string(tree.join("etc/sflm/sprayer.toml")).unwrap();
    assert_eq!(
        config,
        fs::read_to_string(root().join("examples/tractor.toml")).unwrap()
    );
    // dpkg -i as a user would, on a copy-on-write view of this system (nothing stays), then
    // remove and purge: scripts/deb-install-check. Without root or a mount namespace it says
    // why it skips (exit 77), and as root dpkg checks at least that it would install here.
    let check = Command::new(root().join("scripts/deb-install-check"))
        .arg(&deb)
        .output()
        .unwrap();
    let said = format!(
        "{}{}",
        String::from_utf8_lossy(&check.stdout),
        String::from_utf8_lossy(&check.stderr)
    );
    println!("{said}");
    match check.status.code() {
        Some(0) => {
            for step in [
                "== dpkg -i",
                "user: uid=",
                "== dpkg -r sflm",
                "installed, checked, removed and purged",
            ] {
                assert!(said.contains(step), "no {step:?} in:\n{said}");
            }
        }
        Some(77) => {
            let root_user = Command::new("id").arg("-u").output().is_ok_and(|o| o.stdout == b"0\n");
            if root_user && have("dpkg", "dpkg --dry-run --install") {
                let o = Command::new("dpkg")
                    .args(["--dry-run", "--install"])
                    .arg(&deb)
                    .output()
                    .unwrap();
                assert!(
                    o.status.success(),
                    "dpkg --dry-run --install: {}",
                    String::from_utf8_lossy(&o.stderr)
                );
            }
        }
        _ => panic!("scripts/deb-install-check failed:\n{said}"),
    }
}
