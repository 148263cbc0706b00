//! `exc launch SET --check`: what a set needs, checked without starting anything.
//!
//! Every process of the set is checked the way it will check itself when it starts, by
//! the same loaders (so a check cannot pass what the process would refuse): the sensor
//! driver's configuration and DBC against the codec's contract, and its frame source (a
//! SocketCAN interface present, of type CAN and up; a candump log readable); the
//! supervisor's, controller's and LiDAR features' configurations; the planner's model card
//! and weights against the DMP settings; the simulator's scenario; the recorder's output
//! folder. Then the bus: the shared-memory root private to the user, and no set alive under
//! the same prefix. Each finding is one line; any problem makes the check fail (exit 2).

use std::path::{Path, PathBuf};

use exc_bus::{Bus, ServicePrefix};
use exc_messages::channels;

use super::ProcessSet;

/// Where SocketCAN interfaces are looked up (`/sys/class/net` on Linux; tests use a
/// folder of their own).
#[derive(Debug, Clone)]
pub struct Probe {
    /// The sysfs folder of network interfaces.
    pub net_dir: PathBuf,
}

impl Default for Probe {
    fn default() -> Self {
        Self {
            net_dir: PathBuf::from("/sys/class/net"),
        }
    }
}

/// One line of the check: what was looked at and what is wrong with it, if anything.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Finding {
    /// The process (its name in the set) or `bus`.
    pub subject: String,
    /// What was checked, or what is wrong.
    pub text: String,
    /// False when it is wrong.
    pub ok: bool,
}

impl Finding {
    fn ok(subject: &str, text: impl Into<String>) -> Self {
        Self {
            subject: subject.to_owned(),
            text: text.into(),
            ok: true,
        }
    }

    fn wrong(subject: &str, text: impl Into<String>) -> Self {
        Self {
            subject: subject.to_owned(),
            text: text.into(),
            ok: false,
        }
    }

    fn of<E: std::fmt::Display>(subject: &str, ok_text: String, result: Result<(), E>) -> Self {
        match result {
            Ok(()) => Self::ok(subject, ok_text),
            Err(e) => Self::wrong(subject, e.to_string()),
        }
    }
}

/// The value of `--flag VALUE` or `--flag=VALUE` in `args`.
fn flag<'a>(args: &'a [String], name: &str) -> Option<&'a str> {
    let with_eq = format!("{name}=");
    args.iter().enumerate().find_map(|(i, a)| {
        if a == name {
            args.get(i + 1).map(String::as_str)
        } else {
            a.strip_prefix(&with_eq)
        }
    })
}

/// Checks every process of `set` and then the bus under `prefix`.
pub fn check(set: &ProcessSet, prefix: &ServicePrefix, probe: &Probe) -> Vec<Finding> {
    let mut findings = Vec::new();
    for process in &set.processes {
        let name = process.spec.name.as_str();
        let args = &process.spec.args;
        let config = PathBuf::from(flag(args, "--config").unwrap_or("config"));
        let binary = Path::new(&process.spec.binary)
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or_default();
        match binary {
            "exc-sensor-driver" => {
                findings.push(driver_config(name, &config));
                findings.push(frame_source(
                    name,
                    flag(args, "--source").unwrap_or("sim"),
                    probe,
                ));
            }
            "exc-supervisor" => findings.push(Finding::of(
                name,
                format!("{} in range", config.join("supervisor.toml").display()),
                exc_supervisor::Supervision::load(&config, flag(args, "--mode"), false).map(drop),
            )),
            "exc-controller" => findings.push(controller(name, &config, args)),
            "exc-planner" => findings.push(planner(name, &config, args)),
            "exc-lidar-features" => {
                let path = config.join("lidar-features.toml");
                findings.push(Finding::of(
                    name,
                    format!("{} in range", path.display()),
                    exc_terrain::FeatureConfig::load(&path).map(drop),
                ));
            }
            "exc-sim" => {
                let scenario = flag(args, "--scenario").unwrap_or("flat-clay");
                findings.push(Finding::of(
                    name,
                    format!("scenario {scenario} loads"),
                    exc_plant::simulator::SimConfig::load(&config, scenario, &[]).map(drop),
                ));
            }
            "exc-recorder" => findings.push(recorder_out(name, flag(args, "--out"))),
            _ => findings.push(Finding::ok(
                name,
                format!("{} found (no checks of its own)", process.path.display()),
            )),
        }
    }
    findings.extend(bus(prefix));
    findings
}

fn driver_config(name: &str, config: &Path) -> Finding {
    match exc_can::DriverConfig::load(config) {
        Ok(_) => Finding::ok(
            name,
            format!(
                "{} in range; its DBC matches the codec's contract",
                config.join("sensor-driver.toml").display()
            ),
        ),
        Err(e) => Finding::wrong(name, e.to_string()),
    }
}

/// The sensor driver's `--source`: `sim`, `candump:FILE` (readable, with frames) or
/// `socketcan:IFACE` (present in sysfs, a CAN interface, up). Nothing is opened but the
/// candump file.
fn frame_source(name: &str, spec: &str, probe: &Probe) -> Finding {
    match spec.split_once(':') {
        None if spec == "sim" => Finding::ok(name, "frames from the simulator's CAN channel"),
        Some(("candump", path)) if !path.is_empty() => {
            match exc_can::CandumpReplay::open(path, exc_can::ReplayConfig::default()) {
                Ok(_) => Finding::ok(name, format!("candump log {path} readable")),
                Err(e) => Finding::wrong(name, e.to_string()),
            }
        }
        Some(("socketcan", iface)) if !iface.is_empty() => can_interface(name, iface, probe),
        _ => Finding::wrong(
            name,
            format!("--source {spec}: expected sim, candump:FILE or socketcan:IFACE"),
        ),
    }
}

/// Linux's `ARPHRD_CAN` (`include/uapi/linux/if_arp.h`).
const ARPHRD_CAN: u32 = 280;
/// `IFF_UP` (`include/uapi/linux/if.h`).
const IFF_UP: u32 = 0x1;

fn can_interface(name: &str, iface: &str, probe: &Probe) -> Finding {
    let dir = probe.net_dir.join(iface);
    if iface.contains('/') || !dir.is_dir() {
        return Finding::wrong(
            name,
            format!(
                "CAN interface {iface} absent (no {}): a kernel with SocketCAN and the \
                 adapter's driver are needed",
                dir.display()
            ),
        );
    }
    let read = |file: &str| {
        std::fs::read_to_string(dir.join(file))
            .map(|t| t.trim().to_owned())
            .unwrap_or_default()
    };
    let kind = read("type");
    if kind.parse::<u32>() != Ok(ARPHRD_CAN) {
        return Finding::wrong(
            name,
            format!("{iface} is not a CAN interface (type {kind:?}, CAN is {ARPHRD_CAN})"),
        );
    }
    let flags = read("flags");
    let up = u32::from_str_radix(flags.trim_start_matches("0x"), 16).is_ok_and(|f| f & IFF_UP != 0);
    if !up {
        return Finding::wrong(
            name,
            format!(
                "CAN interface {iface} is down: `ip link set {iface} up type can bitrate \
                 BITRATE` (the machine's bus rate)"
            ),
        );
    }
    Finding::ok(name, format!("CAN interface {iface} present and up"))
}

fn controller(name: &str, config: &Path, args: &[String]) -> Finding {
    let mode = flag(args, "--mode").unwrap_or("modulated");
    let soil = flag(args, "--soil").unwrap_or("clay");
    let taught = args.iter().any(|a| a == "--taught-pattern");
    let built = mode
        .parse::<exc_control::ControlMode>()
        .map_err(|e| format!("--mode {mode}: {e}"))
        .and_then(|mode| {
            exc_control::Controller::from_config(config, mode, soil, taught)
                .map(drop)
                .map_err(|e| e.to_string())
        });
    Finding::of(
        name,
        format!(
            "{} in range ({mode}, {soil})",
            config.join("control.toml").display()
        ),
        built,
    )
}

fn planner(name: &str, config: &Path, args: &[String]) -> Finding {
    let max_lowering_m = flag(args, "--max-lowering-m")
        .and_then(|v| v.parse().ok())
        .unwrap_or(5.0);
    if let Some(plan) = flag(args, "--taught-plan") {
        return Finding::of(
            name,
            format!("taught plan {plan} loads"),
            exc_planning::PlanSource::taught(Path::new(plan), max_lowering_m).map(drop),
        );
    }
    let model = flag(args, "--model").unwrap_or("config/planner/model.toml");
    Finding::of(
        name,
        format!("model card {model} and its weights match the DMP settings"),
        exc_planning::PlanSource::learned(
            config,
            Path::new(model),
            exc_planning::FeatureBias::default(),
            max_lowering_m,
        )
        .map(drop),
    )
}

/// The recorder's `--out` must be creatable: its folder exists and is writable.
fn recorder_out(name: &str, out: Option<&str>) -> Finding {
    let Some(out) = out else {
        return Finding::wrong(name, "no --out FILE");
    };
    let path = Path::new(out);
    let folder = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    match std::fs::metadata(folder) {
        Ok(meta) if meta.is_dir() && !meta.permissions().readonly() => {
            Finding::ok(name, format!("log {out} can be written"))
        }
        Ok(_) => Finding::wrong(
            name,
            format!("{}: not a writable folder for {out}", folder.display()),
        ),
        Err(e) => Finding::wrong(
            name,
            format!("{}: {e} (the folder of {out})", folder.display()),
        ),
    }
}

/// The bus: its root private to the user (opening it checks that), and no set alive under
/// the prefix (its processes would beat on the heartbeat channel).
fn bus(prefix: &ServicePrefix) -> Vec<Finding> {
    let bus = match Bus::with_prefix("preflight", prefix.clone()) {
        Ok(bus) => bus,
        Err(e) => return vec![Finding::wrong("bus", e.to_string())],
    };
    let mut findings = vec![Finding::ok("bus", "shared memory private to this user")];
    let live = bus.live_channels().unwrap_or_default();
    let beating = live
        .iter()
        .find(|info| info.name == channels::HEARTBEAT.name)
        .and_then(|info| bus.service_counts(info).ok())
        .map_or(0, |s| s.publishers);
    findings.push(if beating > 0 {
        Finding::wrong(
            "bus",
            format!(
                "a set is alive under the prefix {:?}: {beating} process(es) beat on its \
                 heartbeat channel (stop it, or choose another EXC_PREFIX)",
                prefix.as_str()
            ),
        )
    } else {
        Finding::ok(
            "bus",
            format!("no set alive under the prefix {:?}", prefix.as_str()),
        )
    });
    findings
}

/// The findings as lines: `ok` or `FAIL`, the subject, the text.
pub fn print(findings: &[Finding]) {
    let width = findings.iter().map(|f| f.subject.len()).max().unwrap_or(0);
    for f in findings {
        let mark = if f.ok { "ok  " } else { "FAIL" };
        println!("{mark}  {:<width$}  {}", f.subject, f.text);
    }
    let wrong = findings.iter().filter(|f| !f.ok).count();
    if wrong == 0 {
        println!("preflight: everything the set needs is in place");
    } else {
        println!("preflight: {wrong} problem(s); nothing was started");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn interface(dir: &Path, name: &str, kind: &str, flags: &str) {
        let d = dir.join(name);
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("type"), format!("{kind}\n")).unwrap();
        std::fs::write(d.join("flags"), format!("{flags}\n")).unwrap();
    }

    #[test]
    fn a_can_interface_must_be_present_of_type_can_and_up() {
        let net = tempfile::tempdir().unwrap();
        let probe = Probe {
            net_dir: net.path().to_path_buf(),
        };
        interface(net.path(), "can0", "280", "0x40");
        interface(net.path(), "can1", "280", "0x41");
        interface(net.path(), "eth0", "1", "0x1003");
        let text = |iface: &str| {
            let f = frame_source("sensor-driver", &format!("socketcan:{iface}"), &probe);
            (f.ok, f.text)
        };
        let (ok, down) = text("can0");
        assert!(!ok && down.contains("can0 is down"), "{down}");
        let (ok, up) = text("can1");
        assert!(ok, "{up}");
        let (ok, eth) = text("eth0");
        assert!(!ok && eth.contains("not a CAN interface"), "{eth}");
        let (ok, absent) = text("can7");
        assert!(!ok && absent.contains("can7 absent"), "{absent}");
        let (ok, sneaky) = text("../can1");
        assert!(!ok && sneaky.contains("absent"), "{sneaky}");
    }

    #[test]
    fn sources_and_flags_are_read_as_the_processes_read_them() {
        let probe = Probe::default();
        assert!(frame_source("d", "sim", &probe).ok);
        let bad = frame_source("d", "serial:/dev/ttyS0", &probe);
        assert!(!bad.ok && bad.text.contains("expected sim"), "{}", bad.text);
        let missing = frame_source("d", "candump:/nonexistent/machine.log", &probe);
        assert!(!missing.ok && missing.text.contains("/nonexistent/machine.log"));
        let args: Vec<String> = ["--config", "cfg", "--mode=nominal"]
            .map(String::from)
            .to_vec();
        assert_eq!(flag(&args, "--config"), Some("cfg"));
        assert_eq!(flag(&args, "--mode"), Some("nominal"));
        assert_eq!(flag(&args, "--soil"), None);
    }

    #[test]
    fn a_recorder_needs_a_folder_it_can_write() {
        assert!(recorder_out("recorder", Some("run.mcap")).ok);
        let f = recorder_out("recorder", Some("/nonexistent/dir/run.mcap"));
        assert!(!f.ok && f.text.contains("/nonexistent/dir"), "{}", f.text);
        assert!(!recorder_out("recorder", None).ok);
    }
}
