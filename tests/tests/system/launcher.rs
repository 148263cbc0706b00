//! `exc launch`: start in order, clean stop in reverse order on a signal, a crashed
//! critical process fails the set, a restart policy restarts, a bad set file is a one-line
//! error with exit code 2, and a relaunch after SIGKILL of the whole set starts clean.

#![allow(clippy::unwrap_used)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{Receiver, channel};
use std::time::{Duration, Instant};

use exc_system_tests::{bin_dir, binary, unique_prefix};

struct Launched {
    child: Child,
    lines: Receiver<String>,
    seen: Vec<String>,
}

impl Launched {
    fn start(set: &Path, prefix: &str) -> Self {
        bin_dir();
        let mut child = Command::new(binary("exc"))
            .args(["launch", set.to_str().unwrap()])
            .env(exc_messages::channels::PREFIX_ENV, prefix)
            .stdout(Stdio::piped())
            .spawn()
            .expect("exc launch starts");
        let stdout = child.stdout.take().unwrap();
        let (tx, lines) = channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Self {
            child,
            lines,
            seen: Vec::new(),
        }
    }

    /// Waits for a status line containing `text`; returns it.
    fn expect_line(&mut self, text: &str, timeout: Duration) -> String {
        let deadline = Instant::now() + timeout;
        if let Some(line) = self.seen.iter().find(|l| l.contains(text)) {
            return line.clone();
        }
        while let Some(left) = deadline.checked_duration_since(Instant::now()) {
            match self.lines.recv_timeout(left) {
                Ok(line) => {
                    self.seen.push(line.clone());
                    if line.contains(text) {
                        return line;
                    }
                }
                Err(_) => break,
            }
        }
        panic!(
            "no line with {text:?} within {timeout:?}; saw:\n{}",
            self.seen.join("\n")
        );
    }

    fn pid_of(&mut self, process: &str) -> i32 {
        let line = self.expect_line(
            &format!("{process}: running (pid "),
            Duration::from_secs(30),
        );
        line.rsplit("pid ")
            .next()
            .and_then(|s| s.trim_end_matches(')').parse().ok())
            .expect("pid in the status line")
    }

    fn signal(&self, signal: i32) {
        // SAFETY: the pid of our child.
        unsafe { libc::kill(self.child.id() as i32, signal) };
    }

    fn wait(&mut self, timeout: Duration) -> std::process::ExitStatus {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                // Collect the remaining lines.
                while let Ok(line) = self.lines.recv_timeout(Duration::from_millis(200)) {
                    self.seen.push(line);
                }
                return status;
            }
            assert!(
                Instant::now() < deadline,
                "exc launch did not exit within {timeout:?}"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

impl Drop for Launched {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn alive(pid: i32) -> bool {
    // SAFETY: signal 0 only checks existence.
    unsafe { libc::kill(pid, 0) == 0 }
}

fn write_set(dir: &Path, restart: &str) -> (PathBuf, PathBuf) {
    let out = dir.join("run.mcap");
    let set = dir.join("set.toml");
    std::fs::write(
        &set,
        format!(
            r#"
[set]
name = "test"

[[process]]
name = "recorder"
binary = "exc-recorder"
args = ["--out", "{}"]
critical = true

[[process]]
name = "demo-publisher"
binary = "exc-demo-publisher"
critical = true
{restart}
"#,
            out.display()
        ),
    )
    .unwrap();
    (set, out)
}

#[test]
fn starts_in_order_and_stops_in_reverse_order_on_sigint() {
    let dir = tempfile::tempdir().unwrap();
    let (set, out) = write_set(dir.path(), "");
    let prefix = unique_prefix("launch-stop");
    let mut launched = Launched::start(&set, &prefix);
    let recorder = launched.pid_of("recorder");
    let publisher = launched.pid_of("demo-publisher");
    std::thread::sleep(Duration::from_millis(1500));
    let sent = Instant::now();
    launched.signal(libc::SIGINT);
    let status = launched.wait(Duration::from_secs(10));
    let took = sent.elapsed();
    // Stopped in order, and the exit code says it was interrupted (130 for SIGINT).
    assert_eq!(
        status.code(),
        Some(130),
        "{status}\n{}",
        launched.seen.join("\n")
    );
    assert!(took < Duration::from_millis(2500), "stop took {took:?}");
    let order: Vec<_> = launched
        .seen
        .iter()
        .filter(|l| l.contains(": stopped"))
        .cloned()
        .collect();
    assert_eq!(order.len(), 2, "{order:?}");
    assert!(
        order[0].contains("demo-publisher") && order[1].contains("recorder"),
        "{order:?}"
    );
    assert!(!alive(recorder) && !alive(publisher));
    let read = exc_record::read_log(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!(read.truncated, None, "the recorder finished its log");
    assert!(read.topic("/machine_state").count() > 500);
}

#[test]
fn a_crashed_critical_process_is_restarted_then_fails_the_set() {
    let dir = tempfile::tempdir().unwrap();
    let (set, _out) = write_set(dir.path(), "restart = \"on-failure\"\nrestart_limit = 1");
    let prefix = unique_prefix("launch-crash");
    let mut launched = Launched::start(&set, &prefix);
    let recorder = launched.pid_of("recorder");
    let publisher = launched.pid_of("demo-publisher");
    // SAFETY: a pid the launcher reported for its child.
    unsafe { libc::kill(publisher, libc::SIGKILL) };
    launched.expect_line("killed by signal 9 (SIGKILL)", Duration::from_secs(5));
    let restarted = launched.expect_line("restarted (1 of 1, pid ", Duration::from_secs(5));
    let again: i32 = restarted
        .rsplit("pid ")
        .next()
        .and_then(|s| s.trim_end_matches(')').parse().ok())
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));
    // SAFETY: as above.
    unsafe { libc::kill(again, libc::SIGKILL) };
    let status = launched.wait(Duration::from_secs(10));
    exc_system_tests::cleanup_dead_nodes();
    assert_eq!(status.code(), Some(1), "{}", launched.seen.join("\n"));
    launched.expect_line("critical process failed", Duration::from_secs(1));
    assert!(!alive(recorder), "the rest of the set was stopped");
}

#[test]
fn a_relaunch_after_sigkill_of_everything_starts_clean() {
    let dir = tempfile::tempdir().unwrap();
    let (set, out) = write_set(dir.path(), "");
    let prefix = unique_prefix("launch-kill9");
    let mut first = Launched::start(&set, &prefix);
    let pids = [first.pid_of("recorder"), first.pid_of("demo-publisher")];
    std::thread::sleep(Duration::from_millis(500));
    first.signal(libc::SIGKILL);
    for pid in pids {
        // SAFETY: pids the launcher reported.
        unsafe { libc::kill(pid, libc::SIGKILL) };
    }
    first.wait(Duration::from_secs(5));
    assert!(exc_system_tests::eventually(Duration::from_secs(5), || {
        pids.iter().all(|p| !alive(*p))
    }));

    let mut second = Launched::start(&set, &prefix);
    second.pid_of("recorder");
    second.pid_of("demo-publisher");
    std::thread::sleep(Duration::from_millis(1000));
    second.signal(libc::SIGTERM);
    let status = second.wait(Duration::from_secs(10));
    assert_eq!(
        status.code(),
        Some(143),
        "{status}\n{}",
        second.seen.join("\n")
    );
    let read = exc_record::read_log(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!(read.truncated, None);
    let seqs: Vec<u64> = read
        .topic("/machine_state")
        .map(|m| m.json["header"]["seq"].as_u64().unwrap())
        .collect();
    assert!(
        seqs.len() > 300 && seqs[0] == 0,
        "fresh publisher recorded from seq 0"
    );
}

#[test]
fn a_bad_set_file_is_one_line_naming_file_and_key_with_exit_code_2() {
    let dir = tempfile::tempdir().unwrap();
    let set = dir.path().join("bad.toml");
    std::fs::write(&set, "[set]\nname = \"x\"\n[[process]]\nname = \"a\"\nbinary = \"exc-recorder\"\ncritcal = true\n").unwrap();
    bin_dir();
    let output = Command::new(binary("exc"))
        .args(["launch", set.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&output.stderr);
    let error_lines: Vec<_> = stderr.lines().filter(|l| l.starts_with("exc:")).collect();
    assert_eq!(error_lines.len(), 1, "{stderr}");
    assert!(
        error_lines[0].contains("bad.toml") && error_lines[0].contains("critcal"),
        "{stderr}"
    );

    std::fs::write(
        &set,
        "[set]\nname = \"x\"\n[[process]]\nname = \"a\"\nbinary = \"no-such-exc-binary\"\n",
    )
    .unwrap();
    let output = Command::new(binary("exc"))
        .args(["launch", set.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("process[0].binary") && stderr.contains("no-such-exc-binary"),
        "{stderr}"
    );
}

#[test]
fn a_critical_name_that_is_not_in_the_set_is_refused_before_anything_starts() {
    // Issue 13, finding 7: `critical = ["contoller", …]` started a supervisor that
    // could never enable (or that watched nothing).
    let dir = config_copy();
    let supervisor = dir.path().join("config/supervisor.toml");
    let text = std::fs::read_to_string(&supervisor).unwrap();
    let misspelt = text.replacen("\"controller\"", "\"contoller\"", 1);
    assert_ne!(misspelt, text);
    std::fs::write(&supervisor, misspelt).unwrap();
    let output = std::process::Command::new(binary("exc"))
        .args(["launch", "config/sim.toml", "--seconds", "5"])
        .current_dir(dir.path())
        .env(exc_messages::channels::PREFIX_ENV, unique_prefix("crit"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("supervisor.toml") && stderr.contains("\"contoller\""),
        "{stderr}"
    );
    assert!(!stderr.contains("started"), "nothing started: {stderr}");
}

/// `exc launch SET --check` run in `dir` under `prefix`: its exit code and stdout.
fn preflight(dir: &Path, set: &str, prefix: &str) -> (Option<i32>, String) {
    let output = std::process::Command::new(binary("exc"))
        .args(["launch", set, "--check"])
        .current_dir(dir)
        .env(exc_messages::channels::PREFIX_ENV, prefix)
        .output()
        .unwrap();
    (
        output.status.code(),
        String::from_utf8_lossy(&output.stdout).into_owned(),
    )
}

#[test]
fn the_machine_sets_preflight_names_the_missing_can_interface_and_starts_nothing() {
    let workspace = exc_system_tests::workspace();
    let prefix = unique_prefix("preflight");
    let (code, out) = preflight(&workspace, "config/machine.toml", &prefix);
    println!("{out}");
    // This kernel has no SocketCAN: can0 is the one problem; everything else is in place.
    assert_eq!(code, Some(2), "{out}");
    let failures: Vec<&str> = out.lines().filter(|l| l.starts_with("FAIL")).collect();
    assert_eq!(failures.len(), 1, "{out}");
    assert!(failures[0].contains("CAN interface can0 absent"), "{out}");
    for needle in [
        "DBC matches",
        "model card",
        "supervisor.toml in range",
        "private",
    ] {
        assert!(out.contains(needle), "{needle}: {out}");
    }
    assert!(!workspace.join("machine.mcap").exists(), "nothing started");
}

#[test]
fn preflight_names_every_wrong_piece_on_its_own_line() {
    let dir = config_copy();
    let edit = |file: &str, from: &str, to: &str| {
        let path = dir.path().join("config").join(file);
        let text = std::fs::read_to_string(&path).unwrap();
        let edited = text.replacen(from, to, 1);
        assert_ne!(edited, text, "{file}: {from}");
        std::fs::write(&path, edited).unwrap();
    };
    // A force limit out of range, a DBC that lost the actuator's Enable signal, a model
    // card whose weights do not match, and a candump log that is not there.
    edit(
        "supervisor.toml",
        "force_limit_n = 300000.0",
        "force_limit_n = -1.0",
    );
    edit("excavator.dbc", " Enable ", " Enabled ");
    edit(
        "planner/model.toml",
        "layers = [2, 32, 32, 96]",
        "layers = [2, 32, 32, 97]",
    );
    let prefix = unique_prefix("preflight-bad");
    let (code, out) = preflight(dir.path(), "config/replay.toml", &prefix);
    println!("{out}");
    assert_eq!(code, Some(2), "{out}");
    let fail = |subject: &str, needle: &str| {
        assert!(
            out.lines()
                .any(|l| l.starts_with("FAIL") && l.contains(subject) && l.contains(needle)),
            "{subject} / {needle}: {out}"
        );
    };
    fail("supervisor", "force_limit_n");
    fail("sensor-driver", "Enable");
    fail("planner", "model");
    fail("sensor-driver", "machine.log");

    // A set alive under the prefix is a problem of its own.
    let mut beating = exc_system_tests::Proc::start(
        &binary("exc-demo-publisher"),
        &["--rate-hz", "100"],
        &prefix,
    );
    let found = exc_system_tests::eventually(Duration::from_secs(10), || {
        let (_, out) = preflight(dir.path(), "config/sim.toml", &prefix);
        out.lines()
            .any(|l| l.starts_with("FAIL") && l.contains("a set is alive"))
    });
    beating.signal(libc::SIGTERM);
    beating.wait_for(Duration::from_secs(5));
    assert!(found, "a beating process under the prefix was not seen");
}

#[test]
fn a_candump_log_runs_through_the_live_loop_and_the_set_ends_with_the_log() {
    let dir = config_copy();
    std::fs::create_dir(dir.path().join("out")).unwrap();
    let prefix = unique_prefix("replay");
    let run = |args: &[&str]| {
        std::process::Command::new(binary("exc"))
            .args(args)
            .current_dir(dir.path())
            .env(exc_messages::channels::PREFIX_ENV, &prefix)
            .output()
            .unwrap()
    };
    // One nominal cycle's sensor frames, as the machine's bus would carry them.
    let sim = run(&[
        "sim",
        "--scenario",
        "flat-clay",
        "--mode",
        "nominal",
        "--candump",
        "out/machine.log",
    ]);
    assert!(
        sim.status.success(),
        "{}",
        String::from_utf8_lossy(&sim.stderr)
    );
    let log = std::fs::read_to_string(dir.path().join("out/machine.log")).unwrap();
    let first = log.lines().next().unwrap();
    assert!(
        first.starts_with("(0.000000) can0 ") && first.contains('#'),
        "{first}"
    );

    let started = Instant::now();
    let launch = run(&["launch", "config/replay.toml"]);
    let stdout = String::from_utf8_lossy(&launch.stdout);
    println!("{stdout}");
    assert_eq!(launch.status.code(), Some(0), "{stdout}");
    assert!(
        stdout.contains("sensor-driver: critical process finished; stopping the set"),
        "{stdout}"
    );
    assert!(
        started.elapsed() < Duration::from_secs(60),
        "the set ended with the log"
    );
    let recorded = dir.path().join("replay.mcap");
    if let Some(seen) = exc_system_tests::python_read(&recorded) {
        let count = |topic: &str| seen["topics"][topic]["count"].as_u64().unwrap_or(0);
        // 6.5 s of log at 1 kHz: every millisecond decoded, estimated and supervised.
        assert!(count("/machine_state") >= 6000, "{seen}");
        assert!(count("/force_estimate") >= 6000, "{seen}");
        assert!(count("/supervisor/status") >= 100, "{seen}");
    }
}

/// A temporary folder holding a copy of the repository's `config/`.
fn config_copy() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let status = std::process::Command::new("cp")
        .arg("-r")
        .arg(exc_system_tests::workspace().join("config"))
        .arg(dir.path())
        .status()
        .unwrap();
    assert!(status.success());
    dir
}
