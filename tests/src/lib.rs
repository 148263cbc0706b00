//! Helpers for the integration tests of the process set: the built binaries, a unique
//! service prefix per test, children that are killed when a test fails, and the
//! independent Python MCAP reader.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// The workspace root.
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."))
}

/// Builds the workspace's binaries once per test run (same profile as the tests) and
/// returns the directory that holds them.
pub fn bin_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let release = !cfg!(debug_assertions);
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let mut command = Command::new(cargo);
        command
            .current_dir(workspace())
            .args(["build", "--bins", "--quiet", "--workspace"]);
        if release {
            command.arg("--release");
        }
        let status = command.status().expect("cargo can be run");
        assert!(status.success(), "building the workspace binaries failed");
        let target = std::env::var_os("CARGO_TARGET_DIR")
            .map(PathBuf::from)
            .unwrap_or_else(|| workspace().join("target"));
        target.join(if release { "release" } else { "debug" })
    })
}

/// The shipped flat-clay scenario's taught plan as the file the planner serves with
/// `--taught-plan` (written once per test run).
pub fn taught_plan() -> &'static str {
    static FILE: OnceLock<String> = OnceLock::new();
    FILE.get_or_init(|| {
        let config = workspace().join("config");
        let setup = exc_headless::CycleSetup::load(&config, "flat-clay", &[])
            .expect("the shipped flat-clay scenario loads");
        let path =
            std::env::temp_dir().join(format!("exc-tests-{}-taught.json", std::process::id()));
        setup
            .write_taught_plan(&path)
            .expect("the taught plan can be written to the temp dir");
        path.display().to_string()
    })
}

/// Path of a workspace binary.
pub fn binary(name: &str) -> PathBuf {
    bin_dir().join(name)
}

/// A service prefix no other test (or run) uses.
pub fn unique_prefix(test: &str) -> String {
    use std::sync::atomic::{AtomicU32, Ordering};
    static COUNTER: AtomicU32 = AtomicU32::new(0);
    let n = COUNTER.fetch_add(1, Ordering::SeqCst);
    format!("it-{test}-{}-{n}", std::process::id())
}

/// A child process killed (SIGKILL) and reaped if the test ends before it does.
pub struct Proc {
    child: Option<Child>,
    name: String,
}

impl Proc {
    /// Starts `binary` with `args` under `prefix`, output inherited (visible with
    /// `--nocapture`).
    pub fn start(binary: &Path, args: &[&str], prefix: &str) -> Self {
        Self::start_with(binary, args, prefix, Stdio::inherit())
    }

    /// Like [`Proc::start`], with stdout captured.
    pub fn start_captured(binary: &Path, args: &[&str], prefix: &str) -> Self {
        Self::start_with(binary, args, prefix, Stdio::piped())
    }

    fn start_with(binary: &Path, args: &[&str], prefix: &str, stdout: Stdio) -> Self {
        let child = exc_bus::without_inherited_fds(&mut Command::new(binary))
            .args(args)
            .env(exc_messages::channels::PREFIX_ENV, prefix)
            .env_remove(exc_bus::PROCESS_NAME_ENV)
            .stdout(stdout)
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {}: {e}", binary.display()));
        Self {
            child: Some(child),
            name: binary.display().to_string(),
        }
    }

    /// Process id.
    pub fn pid(&self) -> i32 {
        self.child.as_ref().map_or(0, |c| c.id() as i32)
    }

    /// Sends `signal`.
    pub fn signal(&self, signal: i32) {
        // SAFETY: a pid of a child we have not reaped.
        unsafe { libc::kill(self.pid(), signal) };
    }

    /// Waits up to `timeout` for the exit; returns the status, or None on time-out.
    pub fn wait_for(&mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        let start = Instant::now();
        while start.elapsed() < timeout {
            if let Some(child) = self.child.as_mut()
                && let Ok(Some(status)) = child.try_wait()
            {
                self.child = None;
                return Some(status);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        None
    }

    /// Waits for the exit and returns the status and captured stdout.
    pub fn output(mut self, timeout: Duration) -> (std::process::ExitStatus, String) {
        let mut stdout = self
            .child
            .as_mut()
            .and_then(|c| c.stdout.take())
            .expect("stdout was captured");
        let reader = std::thread::spawn(move || {
            let mut text = String::new();
            let _ = std::io::Read::read_to_string(&mut stdout, &mut text);
            text
        });
        let status = self
            .wait_for(timeout)
            .unwrap_or_else(|| panic!("{} did not exit within {timeout:?}", self.name));
        (status, reader.join().unwrap_or_default())
    }
}

impl Drop for Proc {
    /// SIGTERM, a second to finish, then SIGKILL: a test that ends early leaves no
    /// process behind, and usually no dead iceoryx2 node either.
    fn drop(&mut self) {
        if self.child.is_some() {
            self.signal(libc::SIGTERM);
            if self.wait_for(Duration::from_secs(1)).is_none()
                && let Some(mut child) = self.child.take()
            {
                let _ = child.kill();
                let _ = child.wait();
            }
        }
    }
}

/// Removes what killed processes left in shared memory (opening a node cleans every dead
/// node of the machine's iceoryx2 domain).
pub fn cleanup_dead_nodes() {
    if let Ok(prefix) = exc_bus::ServicePrefix::new("it-cleanup")
        && let Ok(bus) = exc_bus::Bus::with_prefix("it-cleanup", prefix)
    {
        bus.cleanup_dead_nodes();
    }
}

/// Polls `condition` every 10 ms for up to `timeout`.
pub fn eventually(timeout: Duration, mut condition: impl FnMut() -> bool) -> bool {
    let start = Instant::now();
    while start.elapsed() < timeout {
        if condition() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    condition()
}

/// Whether Python can import `module`, the independent checker a test uses. Outside CI a
/// missing one skips the check (and says so); in CI (CI=true) it fails the test, since
/// `.ci/run` installs every checker.
pub fn python_has(module: &str) -> bool {
    let probe = Command::new("python3")
        .args(["-c", &format!("import {module}")])
        .output();
    if probe.map(|o| o.status.success()).unwrap_or(false) {
        return true;
    }
    assert!(
        std::env::var("CI").is_err(),
        "CI needs the Python package {module}: pip install {module}"
    );
    eprintln!("SKIPPED the independent check: python3 -m pip install {module} to run it");
    false
}

/// Reads `file` with the Python `mcap` package and returns what it saw: per topic the
/// message count and the sequence numbers found in the JSON headers. `None` when the
/// package is missing outside CI (the test then says it was skipped); in CI (CI=true) a
/// missing package fails the test.
pub fn python_read(file: &Path) -> Option<serde_json::Value> {
    let script = workspace().join("tests/python/read_mcap.py");
    if !python_has("mcap") {
        return None;
    }
    let output = Command::new("python3")
        .arg(script)
        .arg(file)
        .output()
        .expect("python3 runs");
    assert!(
        output.status.success(),
        "the Python mcap reader rejected {}: {}",
        file.display(),
        String::from_utf8_lossy(&output.stderr)
    );
    Some(serde_json::from_slice(&output.stdout).expect("the script prints JSON"))
}

/// The rows of `table` of an `exc export` dataset in `dir`, read with DuckDB (Hive
/// partitions: each row has its `machine`). `None` when the package is missing outside CI
/// (the test then says it was skipped); in CI (CI=true) a missing package fails the test.
pub fn duckdb_rows(dir: &Path, table: &str) -> Option<Vec<serde_json::Value>> {
    if !python_has("duckdb") {
        return None;
    }
    let output = Command::new("python3")
        .arg(workspace().join("tests/python/read_parquet.py"))
        .arg(dir)
        .arg(table)
        .output()
        .expect("python3 runs");
    assert!(
        output.status.success(),
        "DuckDB rejected the export in {}: {}",
        dir.display(),
        String::from_utf8_lossy(&output.stderr)
    );
    Some(serde_json::from_slice(&output.stdout).expect("the script prints JSON"))
}

/// The per-cycle metrics of DESIGN §9 every cycle's JSON carries (`exc sim`, `exc run`,
/// `exc experiments`).
pub const CYCLE_METRICS: [&str; 12] = [
    "payload_t",
    "fill_ratio",
    "cycle_s",
    "peak_force_n",
    "overload_events",
    "lift_events",
    "drag_events",
    "stall_events",
    "halted",
    "force_rmse_n",
    "observer_rmse_n",
    "max_depth_m",
];

/// Runs `exc <args>` from the repository root (as the README does: `config/`) on its own
/// service prefix, so a command that opens the bus meets no other test's set.
pub fn exc(args: &[&str]) -> std::process::Output {
    exc_with_env(args, &[])
}

/// [`exc`] with these environment variables set (for it and the processes it starts).
pub fn exc_with_env(args: &[&str], env: &[(&str, &str)]) -> std::process::Output {
    std::process::Command::new(binary("exc"))
        .args(args)
        .current_dir(workspace())
        .env(exc_messages::channels::PREFIX_ENV, unique_prefix("cli"))
        .envs(env.iter().copied())
        .output()
        .unwrap_or_else(|e| panic!("exc {args:?}: {e}"))
}

/// The stdout of `exc <args>`, which must succeed.
pub fn exc_ok(args: &[&str]) -> String {
    exc_ok_with_env(args, &[])
}

/// [`exc_ok`] with these environment variables set.
pub fn exc_ok_with_env(args: &[&str], env: &[(&str, &str)]) -> String {
    let out = exc_with_env(args, env);
    assert!(out.status.success(), "{}", failure(args, &out));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// What a failed `exc <args>` said, the part that explains it last: stderr, then its
/// warnings and errors gathered, then stdout (the summary says why a run ended). A CI
/// excerpt keeps the head and the tail of a long failure and cuts the middle.
pub fn failure(args: &[&str], out: &std::process::Output) -> String {
    let stderr = String::from_utf8_lossy(&out.stderr);
    let warnings: Vec<&str> = stderr
        .lines()
        .filter(|l| l.contains(" WARN ") || l.contains(" ERROR ") || l.starts_with("exc: "))
        .collect();
    format!(
        "exc {args:?}: {}\n--- stderr ---\n{stderr}\n--- its warnings and errors ---\n{}\n\
         --- stdout ---\n{}",
        out.status,
        warnings.join("\n"),
        String::from_utf8_lossy(&out.stdout)
    )
}

/// `exc <args>` must refuse its input (exit code 2) with `needle` in what it says.
pub fn exc_refused(args: &[&str], needle: &str) {
    let out = exc(args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
    assert!(stderr.contains(needle), "{args:?}: {stderr}");
}

/// A TCP port nobody listens on now (for a live viewer's address).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .expect("a loopback port")
        .local_addr()
        .expect("its address")
        .port()
}
