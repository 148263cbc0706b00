//! `exc launch SET.toml`: start a process set in order, watch it, stop it in reverse order.
//!
//! The set file (see `config/demo.toml`):
//!
//! ```toml
//! [set]
//! name = "demo"              # shown in status lines
//! stop_timeout_s = 2.0       # SIGTERM → SIGKILL budget for the whole set (default 2)
//!
//! [[process]]
//! name = "recorder"          # unique; also the process's node name on the bus
//! binary = "exc-recorder"    # beside `exc`, or on PATH; a path with '/' is relative to the set file
//! args = ["--out", "demo.mcap"]
//! critical = false           # a failed critical process stops the set, exit code 1; one that exits 0 (a replay at its end) stops it with 0
//! restart = "on-failure"     # "never" (default) or "on-failure"
//! restart_limit = 3          # restarts allowed with on-failure (default 3)
//! wait_ready = true          # wait for its first heartbeat before starting the next (default true)
//! ```

use std::collections::BTreeSet;
use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;
use serde::Deserialize;

use exc_bus::{Bus, PROCESS_NAME_ENV, ServicePrefix, shutdown};
use exc_messages::ProcessState;
use exc_messages::channels::{self, PREFIX_ENV};

use crate::InputError;

/// Start a process set, supervise it, stop it cleanly on Ctrl-C/SIGTERM.
#[derive(clap::Args)]
pub struct Args {
    /// The process set (TOML).
    set: PathBuf,
    /// Stop the set after this many seconds (default: run until Ctrl-C/SIGTERM).
    #[arg(long)]
    seconds: Option<f64>,
    /// Also serve the set's channels live over the Foxglove WebSocket protocol
    /// (`exc-foxglove`, not critical), on HOST:PORT (default 127.0.0.1:8765: loopback
    /// unless you name another address).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = LIVE_VIEW_DEFAULT)]
    pub foxglove: Option<String>,
    /// Start nothing: check what every process of the set needs (configuration, DBC,
    /// model card, CAN interface, candump log, shared memory, no set alive under the
    /// prefix), one line each; exit 2 if anything is missing or wrong.
    #[arg(long, conflicts_with = "seconds")]
    check: bool,
}

mod preflight;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SetFile {
    set: SetSection,
    #[serde(default)]
    process: Vec<ProcessSpec>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SetSection {
    name: String,
    #[serde(default = "default_stop_timeout")]
    stop_timeout_s: f64,
}

fn default_stop_timeout() -> f64 {
    2.0
}

/// When a process that exited is started again.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Restart {
    /// Never.
    #[default]
    Never,
    /// After a non-zero exit or a signal, up to `restart_limit` times.
    OnFailure,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct ProcessSpec {
    name: String,
    binary: String,
    #[serde(default)]
    args: Vec<String>,
    #[serde(default)]
    critical: bool,
    #[serde(default)]
    restart: Restart,
    restart_limit: Option<u32>,
    #[serde(default = "default_true")]
    wait_ready: bool,
}

fn default_true() -> bool {
    true
}

/// A validated set: every binary found, every name unique.
#[derive(Debug)]
pub struct ProcessSet {
    name: String,
    stop_timeout: Duration,
    processes: Vec<Resolved>,
}

#[derive(Debug)]
struct Resolved {
    spec: ProcessSpec,
    path: PathBuf,
    restart_limit: u32,
}

/// Reads and checks a set file. Every error names the file and the key or process.
pub fn load(path: &Path) -> Result<ProcessSet, InputError> {
    let file = path.display();
    let text = std::fs::read_to_string(path)
        .map_err(|e| InputError(format!("cannot read {file}: {e}")))?;
    let parsed: SetFile = toml::from_str(&text).map_err(|e| {
        InputError(format!(
            "{file}: {}",
            e.to_string().trim_end().replace('\n', " ")
        ))
    })?;
    let invalid = |what: String| InputError(format!("{file}: {what}"));
    if parsed.set.name.trim().is_empty() {
        return Err(invalid("set.name must not be empty".into()));
    }
    if !(parsed.set.stop_timeout_s > 0.0 && parsed.set.stop_timeout_s <= 60.0) {
        return Err(invalid(format!(
            "set.stop_timeout_s must be in (0, 60] s, got {}",
            parsed.set.stop_timeout_s
        )));
    }
    if parsed.process.is_empty() {
        return Err(invalid("no [[process]] entries".into()));
    }
    let mut names = BTreeSet::new();
    let mut processes = Vec::new();
    let base = path.parent().unwrap_or(Path::new("."));
    for (index, spec) in parsed.process.into_iter().enumerate() {
        let key = format!("process[{index}]");
        if spec.name.is_empty()
            || spec.name.len() > exc_messages::NAME_CAPACITY
            || !spec
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        {
            return Err(invalid(format!(
                "{key}.name {:?} must be 1-{} characters of A-Z a-z 0-9 - _",
                spec.name,
                exc_messages::NAME_CAPACITY
            )));
        }
        if !names.insert(spec.name.clone()) {
            return Err(invalid(format!("{key}.name {:?} is used twice", spec.name)));
        }
        if spec.restart == Restart::Never && spec.restart_limit.is_some() {
            return Err(invalid(format!(
                "{key}.restart_limit needs restart = \"on-failure\" (process {:?})",
                spec.name
            )));
        }
        let path = resolve_binary(&spec.binary, base).ok_or_else(|| {
            invalid(format!(
                "{key}.binary {:?} of process {:?} not found (looked beside exc, on PATH, \
                 and relative to the set file); build it with `cargo build --release`",
                spec.binary, spec.name
            ))
        })?;
        let restart_limit = spec.restart_limit.unwrap_or(3);
        processes.push(Resolved {
            spec,
            path,
            restart_limit,
        });
    }
    check_critical_names(&processes, &file.to_string())?;
    Ok(ProcessSet {
        name: parsed.set.name,
        stop_timeout: Duration::from_secs_f64(parsed.set.stop_timeout_s),
        processes,
    })
}

/// The supervisor of a set halts on the death or silence of the processes its
/// `supervisor.toml` calls critical, by the names they beat under (their names in the set
/// file): a name that is not one of the set's would keep the machine from ever enabling,
/// or watch nothing. Checked before anything starts.
fn check_critical_names(processes: &[Resolved], file: &str) -> Result<(), InputError> {
    let names: Vec<&str> = processes.iter().map(|p| p.spec.name.as_str()).collect();
    for process in processes
        .iter()
        .filter(|p| p.spec.binary == "exc-supervisor")
    {
        let args = &process.spec.args;
        let dir = args
            .iter()
            .position(|a| a == "--config")
            .and_then(|i| args.get(i + 1))
            .map_or("config", String::as_str);
        let path = Path::new(dir).join("supervisor.toml");
        // An unreadable file is the supervisor's own error to report when it starts.
        let Ok(text) = std::fs::read_to_string(&path) else {
            continue;
        };
        let Ok(table) = text.parse::<toml::Table>() else {
            continue;
        };
        let critical = table
            .get("critical")
            .and_then(toml::Value::as_array)
            .into_iter()
            .flatten()
            .filter_map(toml::Value::as_str);
        for name in critical {
            if !names.contains(&name) {
                return Err(InputError(format!(
                    "{}: critical = [.., {name:?}, ..] is not a process of the set {file} \
                     (its processes: {})",
                    path.display(),
                    names.join(", ")
                )));
            }
        }
    }
    Ok(())
}

fn is_executable(path: &Path) -> bool {
    use std::os::unix::fs::PermissionsExt;
    path.metadata()
        .map(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
        .unwrap_or(false)
}

fn resolve_binary(binary: &str, base: &Path) -> Option<PathBuf> {
    if binary.contains('/') {
        let path = Path::new(binary);
        let path = if path.is_absolute() {
            path.to_path_buf()
        } else {
            base.join(path)
        };
        return is_executable(&path).then_some(path);
    }
    let beside_exc = std::env::current_exe()
        .ok()
        .and_then(|exe| exe.parent().map(|dir| dir.join(binary)));
    let on_path = std::env::var_os("PATH")
        .into_iter()
        .flat_map(|paths| std::env::split_paths(&paths).collect::<Vec<_>>())
        .map(|dir| dir.join(binary));
    beside_exc
        .into_iter()
        .chain(on_path)
        .find(|p| is_executable(p))
}

/// How a child ended, in words.
fn describe(status: ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(code), _) => format!("exit status {code}"),
        (None, Some(signal)) => format!("killed by signal {signal} ({})", signal_name(signal)),
        _ => "ended".into(),
    }
}

fn signal_name(signal: i32) -> &'static str {
    match signal {
        libc::SIGKILL => "SIGKILL",
        libc::SIGTERM => "SIGTERM",
        libc::SIGINT => "SIGINT",
        libc::SIGSEGV => "SIGSEGV",
        libc::SIGABRT => "SIGABRT",
        libc::SIGBUS => "SIGBUS",
        libc::SIGHUP => "SIGHUP",
        _ => "signal",
    }
}

struct Running {
    child: Option<Child>,
    restarts: u32,
    failed: bool,
}

/// Where the status lines go: stdout for `exc launch` (they are its output), stderr for
/// commands whose stdout carries results (`exc run`).
static STATUS_TO_STDERR: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Sends the set's status lines to stderr from now on.
pub fn status_to_stderr() {
    STATUS_TO_STDERR.store(true, std::sync::atomic::Ordering::Relaxed);
}

fn status_line(set: &str, name: &str, what: &str) {
    if STATUS_TO_STDERR.load(std::sync::atomic::Ordering::Relaxed) {
        eprintln!("[{set}] {name}: {what}");
    } else {
        println!("[{set}] {name}: {what}");
        let _ = std::io::stdout().flush();
    }
}

/// Copies a child's output to ours, one line at a time, prefixed with its name.
fn forward(name: String, stream: impl Read + Send + 'static, to_stderr: bool) {
    std::thread::spawn(move || {
        for line in BufReader::new(stream).lines() {
            let Ok(line) = line else { break };
            if to_stderr {
                eprintln!("[{name}] {line}");
            } else {
                println!("[{name}] {line}");
            }
        }
    });
}

fn spawn(process: &Resolved, prefix: &str) -> std::io::Result<Child> {
    let mut command = Command::new(&process.path);
    command
        .args(&process.spec.args)
        .env(PREFIX_ENV, prefix)
        .env(PROCESS_NAME_ENV, &process.spec.name)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        // Own process group: Ctrl-C in the terminal reaches the launcher only, which then
        // stops the set in reverse order.
        .process_group(0);
    // SAFETY: prctl is async-signal-safe; it only sets this child's parent-death signal,
    // so a launcher killed with SIGKILL does not leave its set running.
    unsafe {
        command.pre_exec(|| {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let mut child = exc_bus::without_inherited_fds(&mut command).spawn()?;
    if let Some(out) = child.stdout.take() {
        forward(process.spec.name.clone(), out, false);
    }
    if let Some(err) = child.stderr.take() {
        forward(process.spec.name.clone(), err, true);
    }
    Ok(child)
}

/// Waits until `name` publishes a Running heartbeat, the child exits, or `timeout`.
fn wait_ready(
    heartbeats: &exc_bus::Subscriber<exc_messages::Heartbeat>,
    name: &str,
    child: &mut Child,
    timeout: Duration,
) -> anyhow::Result<Result<(), String>> {
    let start = Instant::now();
    while start.elapsed() < timeout && !shutdown::requested() {
        while let Some(beat) = heartbeats.receive()? {
            if beat.header.source.as_str() == name && beat.state == ProcessState::Running {
                return Ok(Ok(()));
            }
        }
        if let Some(status) = child.try_wait()? {
            return Ok(Err(describe(status)));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    Ok(Err(format!(
        "no heartbeat within {:.1} s",
        timeout.as_secs_f64()
    )))
}

const READY_TIMEOUT: Duration = Duration::from_secs(10);
/// The longest `--seconds` (a year): beyond it a deadline is not a deadline.
const MAX_SECONDS: f64 = 31_536_000.0;
const POLL: Duration = Duration::from_millis(20);

pub fn main(args: Args) -> anyhow::Result<ExitCode> {
    let mut set = load(&args.set)?;
    if let Some(addr) = &args.foxglove {
        set.add_live_view(addr)?;
    }
    if args.check {
        let prefix = ServicePrefix::from_env().map_err(|e| InputError(e.to_string()))?;
        let findings = preflight::check(&set, &prefix, &preflight::Probe::default());
        preflight::print(&findings);
        return Ok(if findings.iter().all(|f| f.ok) {
            ExitCode::SUCCESS
        } else {
            ExitCode::from(2)
        });
    }
    if let Some(seconds) = args.seconds
        && !(seconds > 0.0 && seconds <= MAX_SECONDS)
    {
        return Err(InputError(format!(
            "--seconds must be in (0, {MAX_SECONDS}] s (a year), got {seconds}"
        ))
        .into());
    }
    // Opening the bus removes what a killed set left in shared memory.
    let prefix = ServicePrefix::from_env().map_err(|e| InputError(e.to_string()))?;
    let bus = Bus::with_prefix("launcher", prefix).context("cannot open the bus")?;
    let heartbeats = bus.subscriber(&channels::HEARTBEAT)?;
    supervise_with(&set, &bus, &heartbeats, args.seconds, &mut || Ok(None))
}

/// A process of a polling lockstep set died: the readers it counted as polling are gone
/// ([`exc_bus::WakeBoard::clear`]).
pub(crate) fn forget_pollers(bus: &Bus) {
    if !exc_bus::lockstep_polling() {
        return;
    }
    match exc_bus::WakeBoard::open(&bus.wake_board_path()) {
        Ok(board) => board.clear(),
        Err(error) => tracing::warn!(%error, "cannot clear the wake-up board"),
    }
}

/// A polling lockstep set's wake-up board ([`exc_bus::WakeBoard`]) is made anew for each
/// start (a killed set's may hold counts of processes gone) and removed after the stop.
pub(crate) fn reset_wake_board(bus: &Bus) {
    if !exc_bus::lockstep_polling() {
        return;
    }
    let path = bus.wake_board_path();
    if let Err(error) = exc_bus::WakeBoard::remove(&path) {
        tracing::warn!(path = %path.display(), %error, "cannot remove the wake-up board");
    }
}

/// Where the live view listens when `--foxglove` names no address.
pub const LIVE_VIEW_DEFAULT: &str = "127.0.0.1:8765";

impl ProcessSet {
    /// Adds the live view (`exc-foxglove --bind addr`) as the set's last process: started
    /// when everything else runs, stopped first, and not critical (a viewer's failure
    /// stops nothing).
    pub fn add_live_view(&mut self, addr: &str) -> Result<(), InputError> {
        exc_record::live::parse_bind(addr).map_err(|e| InputError(format!("--foxglove {e}")))?;
        let path = resolve_binary("exc-foxglove", Path::new(".")).ok_or_else(|| {
            InputError("exc-foxglove not found beside exc or on PATH: cargo build --release".into())
        })?;
        if self.processes.iter().any(|p| p.spec.name == "foxglove") {
            return Err(InputError(
                "the set already has a process named foxglove".into(),
            ));
        }
        self.processes.push(Resolved {
            spec: ProcessSpec {
                name: "foxglove".into(),
                binary: "exc-foxglove".into(),
                args: vec!["--bind".into(), addr.into()],
                critical: false,
                restart: Restart::Never,
                restart_limit: None,
                wait_ready: true,
            },
            path,
            restart_limit: 0,
        });
        Ok(())
    }

    /// Adapts the set before it starts: `edit(binary file name, args)` may change a
    /// process's arguments; it returns false to leave the process out.
    pub fn adapt(&mut self, mut edit: impl FnMut(&str, &mut Vec<String>) -> bool) {
        self.processes.retain_mut(|p| {
            let binary = p
                .path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            edit(&binary, &mut p.spec.args)
        });
    }
}

/// Starts the set in order, supervises it like [`main`] and also calls `watch` every
/// poll: `Some(code)` stops the set in order and returns that code (unless a critical
/// process failed first, which returns failure).
pub fn supervise_with(
    set: &ProcessSet,
    bus: &Bus,
    heartbeats: &exc_bus::Subscriber<exc_messages::Heartbeat>,
    seconds: Option<f64>,
    watch: &mut dyn FnMut() -> anyhow::Result<Option<ExitCode>>,
) -> anyhow::Result<ExitCode> {
    let prefix = bus.prefix().as_str();
    reset_wake_board(bus);
    let mut watched_exit = None;
    let name = set.name.as_str();
    let mut running: Vec<Running> = Vec::new();
    let mut critical_failure = false;
    let mut finished = false;

    // Start in order; a process that fails to come up stops the start.
    for process in &set.processes {
        if shutdown::requested() {
            break;
        }
        let spec = &process.spec;
        let mut child = match spawn(process, prefix) {
            Ok(child) => child,
            Err(error) => {
                status_line(
                    name,
                    &spec.name,
                    &format!("cannot start {}: {error}", process.path.display()),
                );
                critical_failure |= spec.critical;
                running.push(Running {
                    child: None,
                    restarts: 0,
                    failed: true,
                });
                if spec.critical {
                    break;
                }
                continue;
            }
        };
        let pid = child.id();
        if spec.wait_ready {
            match wait_ready(heartbeats, &spec.name, &mut child, READY_TIMEOUT)? {
                Ok(()) => status_line(name, &spec.name, &format!("running (pid {pid})")),
                Err(why) => {
                    status_line(name, &spec.name, &format!("did not come up: {why}"));
                    let exited = child.try_wait()?.is_some();
                    running.push(Running {
                        child: (!exited).then_some(child),
                        restarts: 0,
                        failed: true,
                    });
                    if spec.critical {
                        critical_failure = true;
                        break;
                    }
                    continue;
                }
            }
        } else {
            status_line(name, &spec.name, &format!("started (pid {pid})"));
        }
        running.push(Running {
            child: Some(child),
            restarts: 0,
            failed: false,
        });
    }

    let deadline = seconds.map(|s| Instant::now() + Duration::from_secs_f64(s));
    while !critical_failure && !shutdown::requested() {
        if deadline.is_some_and(|d| Instant::now() >= d) {
            break;
        }
        let mut alive = 0;
        for (process, state) in set.processes.iter().zip(running.iter_mut()) {
            let Some(child) = state.child.as_mut() else {
                continue;
            };
            let Some(status) = child.try_wait()? else {
                alive += 1;
                continue;
            };
            state.child = None;
            let spec = &process.spec;
            status_line(name, &spec.name, &format!("exited: {}", describe(status)));
            if !status.success() {
                forget_pollers(bus);
            }
            if status.success() {
                // A critical process that is done (a replay at the end of its log) ends
                // the set: the others cannot do their job without it.
                if spec.critical {
                    status_line(
                        name,
                        &spec.name,
                        "critical process finished; stopping the set",
                    );
                    finished = true;
                }
                continue;
            }
            if process.spec.restart == Restart::OnFailure && state.restarts < process.restart_limit
            {
                state.restarts += 1;
                match spawn(process, prefix) {
                    Ok(child) => {
                        status_line(
                            name,
                            &spec.name,
                            &format!(
                                "restarted ({} of {}, pid {})",
                                state.restarts,
                                process.restart_limit,
                                child.id()
                            ),
                        );
                        state.child = Some(child);
                        alive += 1;
                        continue;
                    }
                    Err(error) => {
                        status_line(name, &spec.name, &format!("cannot restart: {error}"))
                    }
                }
            }
            state.failed = true;
            if spec.critical {
                status_line(
                    name,
                    &spec.name,
                    "critical process failed; stopping the set",
                );
                critical_failure = true;
            }
        }
        if alive == 0 {
            status_line(name, "set", "every process has exited");
            break;
        }
        if finished {
            break;
        }
        // Heartbeats are not needed here; keep the queue from filling.
        while heartbeats.receive()?.is_some() {}
        if let Some(code) = watch()? {
            watched_exit = Some(code);
            break;
        }
        std::thread::sleep(POLL);
    }

    stop(set, &mut running);
    reset_wake_board(bus);
    let failed: Vec<&str> = set
        .processes
        .iter()
        .zip(&running)
        .filter(|(p, r)| p.spec.critical && r.failed)
        .map(|(p, _)| p.spec.name.as_str())
        .collect();
    if failed.is_empty() && !critical_failure {
        Ok(watched_exit.unwrap_or(ExitCode::SUCCESS))
    } else {
        status_line(
            name,
            "set",
            &format!("critical process failed: {}", failed.join(", ")),
        );
        Ok(ExitCode::FAILURE)
    }
}

/// SIGTERM in reverse start order, each given until the shared deadline; then SIGKILL for
/// whatever is left.
fn stop(set: &ProcessSet, running: &mut [Running]) {
    let name = set.name.as_str();
    let deadline = Instant::now() + set.stop_timeout;
    for (process, state) in set.processes.iter().zip(running.iter_mut()).rev() {
        let Some(child) = state.child.as_mut() else {
            continue;
        };
        // SAFETY: kill with a pid we spawned and have not reaped yet.
        unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
        while Instant::now() < deadline {
            if let Ok(Some(status)) = child.try_wait() {
                status_line(
                    name,
                    &process.spec.name,
                    &format!("stopped: {}", describe(status)),
                );
                if process.spec.critical && !status.success() {
                    state.failed = true;
                }
                state.child = None;
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }
    for (process, state) in set.processes.iter().zip(running.iter_mut()).rev() {
        if let Some(mut child) = state.child.take() {
            let _ = child.kill();
            let status = child.wait();
            status_line(
                name,
                &process.spec.name,
                &format!(
                    "did not stop within {:.1} s: {}",
                    set.stop_timeout.as_secs_f64(),
                    status.map(describe).unwrap_or_else(|e| e.to_string())
                ),
            );
            if process.spec.critical {
                state.failed = true;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, text: &str) -> PathBuf {
        let path = dir.join("set.toml");
        std::fs::write(&path, text).unwrap();
        path
    }

    fn error_of(text: &str) -> String {
        let dir = tempfile::tempdir().unwrap();
        load(&write(dir.path(), text)).unwrap_err().0
    }

    const GOOD: &str = r#"
[set]
name = "t"
[[process]]
name = "a"
binary = "/bin/sleep"
args = ["10"]
critical = true
restart = "on-failure"
restart_limit = 2
wait_ready = false
"#;

    #[test]
    fn a_good_set_loads() {
        let dir = tempfile::tempdir().unwrap();
        let set = load(&write(dir.path(), GOOD)).unwrap();
        assert_eq!(set.processes.len(), 1);
        assert_eq!(set.processes[0].restart_limit, 2);
        assert_eq!(set.stop_timeout, Duration::from_secs(2));
    }

    #[test]
    fn errors_name_the_file_and_the_key() {
        let unknown = error_of(&GOOD.replace("critical = true", "critcal = true"));
        assert!(
            unknown.contains("set.toml") && unknown.contains("critcal"),
            "{unknown}"
        );
        let missing = error_of(&GOOD.replace("/bin/sleep", "no-such-binary-xyz"));
        assert!(
            missing.contains("process[0].binary") && missing.contains("no-such-binary-xyz"),
            "{missing}"
        );
        let duplicate = error_of(&format!(
            "{GOOD}{}",
            &GOOD[GOOD.find("[[process]]").unwrap()..]
        ));
        assert!(duplicate.contains("used twice"), "{duplicate}");
        let limit = error_of(&GOOD.replace("restart = \"on-failure\"", "restart = \"never\""));
        assert!(limit.contains("restart_limit"), "{limit}");
        let policy = error_of(&GOOD.replace("on-failure", "always"));
        assert!(policy.contains("always"), "{policy}");
        let empty = error_of("[set]\nname = \"t\"\n");
        assert!(empty.contains("no [[process]]"), "{empty}");
        let syntax = error_of("[set\nname=");
        assert!(syntax.contains("set.toml"), "{syntax}");
        let missing_file = load(Path::new("/nonexistent/set.toml")).unwrap_err().0;
        assert!(
            missing_file.contains("/nonexistent/set.toml"),
            "{missing_file}"
        );
    }

    #[test]
    fn exit_statuses_read_as_words() {
        assert_eq!(describe(ExitStatus::from_raw(1 << 8)), "exit status 1");
        assert_eq!(
            describe(ExitStatus::from_raw(9)),
            "killed by signal 9 (SIGKILL)"
        );
    }
}
