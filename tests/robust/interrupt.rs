//! An interrupted run never leaves a folder that looks complete but is not.
//! `twin run` writes an `INCOMPLETE` file into the output folder before its
//! first output and removes it after its last (the recording), and removes
//! the `summary.json` of an earlier run there first. So after a kill at any
//! moment the folder is absent, does not look complete (no `summary.json`,
//! or marked `INCOMPLETE`), or is complete (every file of an uninterrupted
//! run, byte-identical but for the recording, which carries its own ids and
//! times).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

const SCENE: &str = "scenes/paper/table1.toml";
const ARGS: [&str; 4] = ["--seeds", "2", "--threads", "2"];

fn files(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_owned()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().to_owned();
                let bytes = if rel == Path::new("run.rrd") {
                    Vec::new()
                } else {
                    std::fs::read(&p).unwrap()
                };
                out.insert(rel, bytes);
            }
        }
    }
    out
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let p = e.unwrap().path();
        let dest = to.join(p.file_name().unwrap());
        if p.is_dir() {
            copy_dir(&p, &dest);
        } else {
            std::fs::copy(&p, &dest).unwrap();
        }
    }
}

/// What a kill left behind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Left {
    Absent,
    NoSummary,
    MarkedIncomplete,
    Complete,
}

fn judge(out: &Path, reference: &BTreeMap<PathBuf, Vec<u8>>, when: &str) -> Left {
    if !out.exists() {
        return Left::Absent;
    }
    if out.join("INCOMPLETE").exists() {
        return Left::MarkedIncomplete;
    }
    if !out.join("summary.json").exists() {
        return Left::NoSummary;
    }
    let got = files(out);
    assert_eq!(
        got.keys().collect::<Vec<_>>(),
        reference.keys().collect::<Vec<_>>(),
        "{when}: a folder that looks complete (summary.json, no INCOMPLETE) is not"
    );
    for (k, v) in reference {
        assert!(
            &got[k] == v,
            "{when}: {} differs from a full run's",
            k.display()
        );
    }
    Left::Complete
}

#[test]
fn a_killed_run_leaves_no_folder_that_looks_complete() {
    let tmp = tempfile::tempdir().unwrap();
    let full = tmp.path().join("full");
    let start = Instant::now();
    let o = crate::twin_bin()
        .args(["run", SCENE])
        .args(ARGS)
        .arg("--out")
        .arg(&full)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let took = start.elapsed();
    let reference = files(&full);
    assert!(reference.contains_key(Path::new("run.rrd")));
    assert!(!reference.contains_key(Path::new("INCOMPLETE")));
    let mut seen = BTreeMap::new();
    // Kills spread over the run, into a fresh folder and into one that
    // holds a complete earlier run (whose files a partial run would mix with).
    for earlier in [false, true] {
        for i in 0..12u32 {
            let out = tmp.path().join(format!("killed-{earlier}-{i}"));
            if earlier {
                copy_dir(&full, &out);
            }
            let delay = took.mul_f64(f64::from(i) / 10.0);
            let mut child = crate::twin_bin()
                .args(["run", SCENE])
                .args(ARGS)
                .arg("--out")
                .arg(&out)
                .stdout(std::process::Stdio::null())
                .stderr(std::process::Stdio::null())
                .spawn()
                .unwrap();
            std::thread::sleep(delay.max(Duration::from_millis(1)));
            let _ = child.kill();
            child.wait().unwrap();
            let when = format!("killed after {delay:?} (earlier run there: {earlier})");
            *seen.entry(judge(&out, &reference, &when)).or_insert(0) += 1;
        }
    }
    // The spread of outcomes depends on the machine's load; printed for the log.
    eprintln!("outcomes of 24 kills: {seen:?}");
}
