//! Bad input and faults against the `tarmac` binary (issue 18): a failed or closed stdout, sizes
//! past their limits, duplicate route ids and special output files each end in a clear error or a
//! quiet, conventional exit — never a panic (exit 101), an abort (134) or a lost file.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

fn tarmac() -> Command {
    Command::new(env!("CARGO_BIN_EXE_tarmac"))
}

/// A fresh, empty directory for one test.
fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("cli-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Runs `args` and expects exit 1 with an error containing `needle` (and no panic).
fn fails_with(args: &[&str], needle: &str) -> String {
    let out = tarmac().args(args).output().unwrap();
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{args:?}: {err}");
    assert!(!err.contains("panicked"), "{args:?}: {err}");
    assert!(err.contains(needle), "{args:?}: {err} should say {needle}");
    err
}

#[cfg(target_os = "linux")]
#[test]
fn a_full_stdout_is_an_error_not_a_panic() {
    for args in [
        &["map", "info", "Town01", "--json"][..],
        &["map", "info", "Town01"][..],
        &["--help"][..],
    ] {
        let full = std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/full")
            .unwrap();
        let out = tarmac()
            .args(args)
            .stdout(Stdio::from(full))
            .output()
            .unwrap();
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert!(
            err.contains("error: writing to standard output: No space left on device"),
            "{args:?}: {err}"
        );
    }
}

#[cfg(unix)]
#[test]
fn a_closed_pipe_ends_quietly() {
    use std::os::unix::process::ExitStatusExt;
    let mut child = tarmac()
        .args(["map", "info", "Town01", "--json"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The reader goes away before anything is written (`| head -0`).
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let err = stderr(&out);
    assert!(err.is_empty(), "{err}");
    assert!(
        out.status.signal() == Some(libc_sigpipe()) || out.status.code() == Some(141),
        "{:?}",
        out.status
    );
}

/// SIGPIPE's number (13 on every Unix this runs on).
#[cfg(unix)]
fn libc_sigpipe() -> i32 {
    13
}

#[test]
fn sizes_past_their_limits_are_errors_naming_them() {
    let dir = scratch("limits");
    fails_with(
        &[
            "map",
            "render",
            "Town01",
            "-o",
            dir.join("m.png").to_str().unwrap(),
            "--max-side",
            "1000000",
            "--px-per-m",
            "1000",
        ],
        "--max-side must be at most 16384",
    );
    let scene = dir.join("scene.json");
    std::fs::write(
        &scene,
        r#"{"town": "Town01", "ego": {"x": 0, "y": 0, "yaw": 0, "v": 0}}"#,
    )
    .unwrap();
    // Too large for any image, and 0 (which once meant 1).
    for (scale, needle) in [
        ("100000", "--scale 100000"),
        ("0", "--scale must be at least 1, not 0"),
    ] {
        fails_with(
            &[
                "bev",
                "render",
                "--scene",
                scene.to_str().unwrap(),
                "-o",
                dir.join("b.png").to_str().unwrap(),
                "--scale",
                scale,
            ],
            needle,
        );
    }
    assert!(!dir.join("m.png").exists() && !dir.join("b.png").exists());
}

/// A route file whose two routes share id 0: `eval` would keep one result, `drive` pick one.
#[test]
fn duplicate_route_ids_are_refused_by_eval_and_drive() {
    let dir = scratch("dup-ids");
    let routes = dir.join("dup.xml");
    std::fs::write(
        &routes,
        "<routes>\n<route id=\"0\" town=\"Town01\">\n<waypoint x=\"0\" y=\"0\"/>\n</route>\n\
         <route id=\"0\" town=\"Town01\">\n<waypoint x=\"1\" y=\"1\"/>\n</route>\n</routes>\n",
    )
    .unwrap();
    let out = dir.join("out");
    fails_with(
        &[
            "eval",
            "--agent",
            "expert",
            "--routes",
            routes.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        "dup.xml:5: <route id=\"0\"> repeats the id of the route at line 2",
    );
    fails_with(
        &[
            "drive",
            "Town01",
            "--route",
            &format!("{}:0", routes.display()),
        ],
        "repeats the id",
    );
}

#[test]
fn eval_refuses_runaway_seeds_and_jobs() {
    let dir = scratch("runaway");
    let out = dir.join("out");
    let base = [
        "eval",
        "--agent",
        "expert",
        "--routes",
        "random-Town01-1",
        "--traffic",
        "empty",
        "--out",
        out.to_str().unwrap(),
    ];
    let mut seeds = base.to_vec();
    seeds.extend(["--seeds", "0..100000000"]);
    fails_with(&seeds, "at most 10000 are allowed");
    let mut jobs = base.to_vec();
    jobs.extend(["--jobs", "100000"]);
    fails_with(&jobs, "cannot start 100000 worker threads: at most 1024");
}

#[cfg(unix)]
#[test]
fn an_output_fifo_is_written_through_not_replaced() {
    use std::os::unix::fs::FileTypeExt;
    let dir = scratch("fifo");
    let fifo = dir.join("f.png");
    let status = Command::new("mkfifo").arg(&fifo).status().unwrap();
    assert!(status.success());
    let (tx, rx) = std::sync::mpsc::channel();
    {
        let fifo = fifo.clone();
        std::thread::spawn(move || tx.send(std::fs::read(fifo).unwrap()));
    }
    let out = tarmac()
        .args(["map", "render", "Town01", "--max-side", "64", "-o"])
        .arg(&fifo)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    // A FIFO replaced by a regular file would leave the reader waiting for ever.
    let png = rx
        .recv_timeout(std::time::Duration::from_secs(30))
        .expect("nothing came through the FIFO");
    assert!(png.starts_with(b"\x89PNG"), "{} bytes", png.len());
    assert!(std::fs::metadata(&fifo).unwrap().file_type().is_fifo());
}

#[test]
fn an_empty_opendrive_file_is_no_map() {
    let dir = scratch("empty-xodr");
    let xodr = dir.join("empty.xodr");
    std::fs::write(&xodr, "<OpenDRIVE></OpenDRIVE>\n").unwrap();
    fails_with(
        &["map", "info", xodr.to_str().unwrap()],
        "empty.xodr:1: <OpenDRIVE>: missing <header>",
    );
}

#[test]
fn a_route_for_another_town_says_so() {
    let devtest = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/routes/lb1_routes_devtest.xml"
    );
    let text = std::fs::read_to_string(devtest).unwrap();
    let first = text
        .lines()
        .find(|l| l.contains("<route "))
        .unwrap()
        .to_string();
    let town = first
        .split("town=\"")
        .nth(1)
        .unwrap()
        .split('"')
        .next()
        .unwrap();
    let id = first
        .split("id=\"")
        .nth(1)
        .unwrap()
        .split('"')
        .next()
        .unwrap();
    let other = if town == "Town02" { "Town01" } else { "Town02" };
    fails_with(
        &["drive", other, "--route", &format!("{devtest}:{id}")],
        &format!("route '{id}' is for {town}, not {other}"),
    );
}

/// Counts of work are bounded before any is done: each would otherwise run for days (or abort
/// when its bookkeeping no longer fits).
#[test]
fn counts_of_work_past_their_limits_are_refused() {
    let dir = scratch("work-limits");
    let out = dir.join("out");
    let out = out.to_str().unwrap();
    fails_with(
        &["collect", "ego", "--episodes", "100000000", "--out", out],
        "`episodes` is 100000000; at most 100000 is allowed",
    );
    fails_with(
        &["collect", "ego", "--max-steps", "1000000000", "--out", out],
        "`max_steps` is 1000000000; at most 72000",
    );
    fails_with(
        &[
            "collect",
            "ego",
            "--hold-min",
            "10",
            "--hold-max",
            "2",
            "--out",
            out,
        ],
        "need 1 <= --hold-min <= --hold-max",
    );
    fails_with(
        &["collect", "world", "--threads", "100000", "--out", out],
        "`threads` is 100000; at most 1024",
    );
    fails_with(
        &["collect", "world", "--steps", "1000000000", "--out", out],
        "`steps` is 1000000000; at most 72000",
    );
    assert!(
        !dir.join("out").exists(),
        "a refused collection made its directory"
    );
    fails_with(
        &["eval-ego", "--data", out, "--expert-episodes", "100000000"],
        "`--expert-episodes` is 100000000; at most 100000",
    );
}
