//! `exc export LOG.mcap… --out DIR`: logs as Parquet tables, for fleet-scale analysis.
//!
//! Three tables, each a folder of Parquet files partitioned by machine (Hive style, so
//! that the exports of many machines copied into one folder are one dataset for DuckDB,
//! Polars or Spark):
//!
//! * `DIR/cycles/machine=ID/RUN.parquet`: one row per digging cycle, as `exc report`
//!   finds them, with the DESIGN §9 metrics a log holds (payload, fill, cycle time, peak
//!   force estimated and true, overload episodes by kind and time, force vs pattern and
//!   observer RMS, halts) and the log's scenario and mode.
//! * `DIR/events/machine=ID/RUN.parquet`: the supervisor's events.
//! * `DIR/series/machine=ID/RUN.parquet`: the force estimate, the pattern and its
//!   spread, and the plant's truth (true load, tip, bucket), at the report's 10 ms grid.
//!
//! `ID` is the log's `machine` metadata (the recorder writes `EXC_MACHINE_ID` or the host
//! name; `exc sim` writes `sim`), or `--machine`. `RUN` is the log's file name without
//! `.mcap`. Every log is read and checked before anything is written; a log that is not
//! MCAP, truncated or damaged is refused naming it (`exc recover` mends one), and the
//! files appear under their names only when complete (written beside, then renamed).

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Instant;

use anyhow::Context;
use parquet::basic::Compression;
use parquet::data_type::{BoolType, ByteArray, ByteArrayType, DoubleType, Int64Type};
use parquet::file::properties::WriterProperties;
use parquet::file::writer::SerializedFileWriter;
use parquet::schema::parser::parse_message_type;

use exc_report::{Analysis, SAMPLE_S};

use crate::InputError;

/// Export MCAP logs as Parquet tables (cycles, supervisor events, time series).
#[derive(clap::Args)]
pub struct Args {
    /// The logs (`exc run --record`, `exc sim --record`, the recorder's).
    #[arg(required = true)]
    logs: Vec<PathBuf>,
    /// The dataset folder (created if missing; a run exported again is replaced).
    #[arg(long)]
    out: PathBuf,
    /// The machine id to file the logs under, instead of their `machine` metadata.
    #[arg(long)]
    machine: Option<String>,
    /// The configuration directory (`excavator.toml`: the rated load of the fill ratio;
    /// `lidar-features.toml`: the report's terrain strip).
    #[arg(long, default_value = "config")]
    config: PathBuf,
}

/// One column of a table.
pub(crate) enum Column {
    F64(Vec<Option<f64>>),
    I64(Vec<Option<i64>>),
    Bool(Vec<Option<bool>>),
    Str(Vec<String>),
}

impl Column {
    fn schema(&self, name: &str) -> String {
        match self {
            Column::F64(_) => format!("OPTIONAL DOUBLE {name};"),
            Column::I64(_) => format!("OPTIONAL INT64 {name};"),
            Column::Bool(_) => format!("OPTIONAL BOOLEAN {name};"),
            Column::Str(_) => format!("REQUIRED BYTE_ARRAY {name} (UTF8);"),
        }
    }
}

/// A table: named columns of equal length.
#[derive(Default)]
pub(crate) struct Table {
    columns: Vec<(String, Column)>,
}

impl Table {
    fn add(&mut self, name: &str, column: Column) -> &mut Self {
        self.columns.push((name.to_owned(), column));
        self
    }

    /// A table of JSON objects, one row each: nested objects flattened to dotted names
    /// (`params.slope_deg`), arrays kept as JSON text. A column's type is that of its
    /// first value that is not null (numbers are doubles); a value of another type, or
    /// a key a row lacks, is null (text: empty).
    pub(crate) fn from_json(rows: &[serde_json::Value]) -> Table {
        use serde_json::Value;
        fn flatten(prefix: &str, value: &Value, out: &mut Vec<(String, Value)>) {
            match value {
                Value::Object(map) => {
                    for (k, v) in map {
                        let name = if prefix.is_empty() {
                            k.clone()
                        } else {
                            format!("{prefix}.{k}")
                        };
                        flatten(&name, v, out);
                    }
                }
                Value::Array(_) => out.push((prefix.to_owned(), Value::String(value.to_string()))),
                other => out.push((prefix.to_owned(), other.clone())),
            }
        }
        let flat: Vec<std::collections::BTreeMap<String, Value>> = rows
            .iter()
            .map(|row| {
                let mut out = Vec::new();
                flatten("", row, &mut out);
                out.into_iter().collect()
            })
            .collect();
        let mut names: Vec<String> = Vec::new();
        for row in &flat {
            for name in row.keys() {
                if !names.contains(name) {
                    names.push(name.clone());
                }
            }
        }
        let mut table = Table::default();
        for name in names {
            let first = flat
                .iter()
                .filter_map(|r| r.get(&name))
                .find(|v| !v.is_null());
            let column = match first {
                Some(Value::Bool(_)) => Column::Bool(
                    flat.iter()
                        .map(|r| r.get(&name).and_then(Value::as_bool))
                        .collect(),
                ),
                Some(Value::String(_)) => Column::Str(
                    flat.iter()
                        .map(|r| {
                            r.get(&name)
                                .and_then(Value::as_str)
                                .unwrap_or("")
                                .to_owned()
                        })
                        .collect(),
                ),
                _ => Column::F64(
                    flat.iter()
                        .map(|r| r.get(&name).and_then(Value::as_f64))
                        .collect(),
                ),
            };
            table.columns.push((parquet_name(&name), column));
        }
        table
    }

    pub(crate) fn rows(&self) -> usize {
        self.columns.first().map_or(0, |(_, c)| match c {
            Column::F64(v) => v.len(),
            Column::I64(v) => v.len(),
            Column::Bool(v) => v.len(),
            Column::Str(v) => v.len(),
        })
    }

    /// Writes the table as one Parquet file (one row group, Snappy).
    pub(crate) fn write(&self, path: &Path, metadata: &[(&str, &str)]) -> anyhow::Result<()> {
        let fields: Vec<String> = self.columns.iter().map(|(n, c)| c.schema(n)).collect();
        let schema = Arc::new(parse_message_type(&format!(
            "message exc {{ {} }}",
            fields.join(" ")
        ))?);
        let properties = WriterProperties::builder()
            .set_compression(Compression::SNAPPY)
            .set_key_value_metadata(Some(
                metadata
                    .iter()
                    .map(|(k, v)| {
                        parquet::file::metadata::KeyValue::new(k.to_string(), v.to_string())
                    })
                    .collect(),
            ))
            .build();
        let file =
            File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
        let mut writer = SerializedFileWriter::new(file, schema, Arc::new(properties))?;
        let mut group = writer.next_row_group()?;
        for (_, column) in &self.columns {
            let mut out = group.next_column()?.context("a column per schema field")?;
            match column {
                Column::F64(values) => {
                    let (present, levels) = optional(values);
                    out.typed::<DoubleType>()
                        .write_batch(&present, Some(&levels), None)?;
                }
                Column::I64(values) => {
                    let (present, levels) = optional(values);
                    out.typed::<Int64Type>()
                        .write_batch(&present, Some(&levels), None)?;
                }
                Column::Bool(values) => {
                    let (present, levels) = optional(values);
                    out.typed::<BoolType>()
                        .write_batch(&present, Some(&levels), None)?;
                }
                Column::Str(values) => {
                    let bytes: Vec<ByteArray> = values
                        .iter()
                        .map(|s| ByteArray::from(s.as_bytes().to_vec()))
                        .collect();
                    out.typed::<ByteArrayType>()
                        .write_batch(&bytes, None, None)?;
                }
            }
            out.close()?;
        }
        group.close()?;
        writer.close()?;
        Ok(())
    }
}

/// A column name the schema parser takes: letters, digits and `_` (a dotted JSON path
/// becomes `params__slope_deg`).
fn parquet_name(name: &str) -> String {
    name.replace('.', "__")
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// The present values and the definition levels (1 present, 0 null) of an optional column.
fn optional<T: Copy>(values: &[Option<T>]) -> (Vec<T>, Vec<i16>) {
    let present = values.iter().filter_map(|v| *v).collect();
    let levels = values.iter().map(|v| i16::from(v.is_some())).collect();
    (present, levels)
}

/// A log, read and checked.
struct Log {
    path: PathBuf,
    run: String,
    machine: String,
    analysis: Analysis,
}

/// A name usable as a file name and a partition value: letters, digits, `-`, `_`, `.`.
fn clean(name: &str) -> String {
    let cleaned: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.') {
                c
            } else {
                '_'
            }
        })
        .collect();
    if cleaned.is_empty() || cleaned.starts_with('.') {
        format!("_{cleaned}")
    } else {
        cleaned
    }
}

fn read(
    path: &Path,
    machine: Option<&str>,
    strip: &exc_terrain::FeatureConfig,
) -> anyhow::Result<Log> {
    let input = |e: String| anyhow::Error::new(InputError(e));
    let bytes =
        std::fs::read(path).map_err(|e| input(format!("cannot read {}: {e}", path.display())))?;
    let analysis = exc_report::analyse(&bytes, strip)
        .map_err(|e| input(format!("{}: not a readable MCAP log: {e}", path.display())))?;
    if let Some(why) = &analysis.truncated {
        return Err(input(format!(
            "{}: truncated ({why}); `exc recover` makes a complete log of it; nothing was written",
            path.display()
        )));
    }
    if let Some(damage) = analysis.damage.first() {
        return Err(input(format!(
            "{}: damaged ({damage}); `exc recover` makes a clean log of it; nothing was written",
            path.display()
        )));
    }
    let recorded = analysis
        .metadata
        .get("exc.recorder")
        .and_then(|m| m.get("machine"))
        .cloned();
    let machine = clean(
        machine
            .map(str::to_owned)
            .or(recorded)
            .as_deref()
            .unwrap_or("unknown"),
    );
    let stem = path
        .file_name()
        .map(|n| n.to_string_lossy().trim_end_matches(".mcap").to_owned())
        .unwrap_or_default();
    Ok(Log {
        path: path.to_path_buf(),
        run: clean(&stem),
        machine,
        analysis,
    })
}

/// RMS of `values` (None when empty).
fn rms(values: impl Iterator<Item = f64>) -> Option<f64> {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v * v, n + 1));
    (n > 0).then(|| (sum / n as f64).sqrt())
}

fn cycles(log: &Log, rated_kg: f64) -> Table {
    let a = &log.analysis;
    let meta = |key: &str| {
        a.metadata
            .get("exc.recorder")
            .and_then(|m| m.get(key))
            .cloned()
            .unwrap_or_default()
    };
    let rows = a.cycles();
    let truth_at = truth_index(a);
    let inside = |t: f64, (from, to): (f64, f64)| t >= from && t <= to;
    let halts_in = |span: (f64, f64)| {
        a.events
            .iter()
            .filter(|e| inside(e.t_s, span) && e.text.starts_with("halted"))
            .map(|e| e.text.clone())
            .collect::<Vec<_>>()
    };
    let force_rmse = |span| {
        rms(a
            .force
            .iter()
            .filter(|p| inside(p.t_s, span) && p.pattern_n > 0.0 && p.estimate_n.is_finite())
            .map(|p| p.estimate_n - p.pattern_n))
    };
    let observer_rmse = |span| {
        rms(a
            .force
            .iter()
            .filter(|p| inside(p.t_s, span))
            .filter_map(|p| {
                let truth = truth_at(p.t_s)?;
                p.estimate_n
                    .is_finite()
                    .then_some(p.estimate_n - truth.force_n)
            }))
    };
    let f = |g: &dyn Fn(&exc_report::CycleRow) -> Option<f64>| {
        Column::F64(rows.iter().map(g).collect())
    };
    let i = |g: &dyn Fn(&exc_report::CycleRow) -> Option<i64>| {
        Column::I64(rows.iter().map(g).collect())
    };
    let episodes =
        |k: usize| move |c: &exc_report::CycleRow| c.overloads.map(|(e, _)| i64::from(e[k]));
    let mut t = Table::default();
    t.add("run", Column::Str(vec![log.run.clone(); rows.len()]))
        .add("scenario", Column::Str(vec![meta("scenario"); rows.len()]))
        .add("mode", Column::Str(vec![meta("mode"); rows.len()]))
        .add("cycle", i(&|c| i64::try_from(c.cycle).ok()))
        .add("start_s", f(&|c| Some(c.span_s.0)))
        .add("end_s", f(&|c| Some(c.span_s.1)))
        .add("cycle_s", f(&|c| Some(c.span_s.1 - c.span_s.0)))
        .add("payload_t", f(&|c| c.max_bucket_t))
        .add(
            "fill_ratio",
            f(&|c| c.max_bucket_t.map(|t| t * 1e3 / rated_kg)),
        )
        .add("dumped_t", f(&|c| c.dumped_t))
        .add("peak_force_n", f(&|c| c.peak_estimate_n))
        .add("peak_true_force_n", f(&|c| c.peak_true_n))
        .add("lift_events", i(&episodes(0)))
        .add("drag_events", i(&episodes(1)))
        .add("stall_events", i(&episodes(2)))
        .add(
            "overload_events",
            i(&|c| c.overloads.map(|(e, _)| i64::from(e.iter().sum::<u32>()))),
        )
        .add("overload_s", f(&|c| c.overloads.map(|(_, s)| s)))
        .add("force_rmse_n", f(&|c| force_rmse(c.span_s)))
        .add("observer_rmse_n", f(&|c| observer_rmse(c.span_s)))
        .add(
            "halted",
            Column::Bool(
                rows.iter()
                    .map(|c| Some(!halts_in(c.span_s).is_empty()))
                    .collect(),
            ),
        )
        .add(
            "halts",
            Column::Str(rows.iter().map(|c| halts_in(c.span_s).join("; ")).collect()),
        );
    plan_and_terrain(a, &rows, &mut t);
    t
}

/// The plan each cycle followed and the terrain fit it was made from: `plan_*` and
/// `features_*` columns, null where the log has none (an operator's log, a taught plan, a
/// recorder started late).
fn plan_and_terrain(a: &Analysis, rows: &[exc_report::CycleRow], t: &mut Table) {
    use exc_messages::{NominalPlan, TerrainFeatures};
    let plans: Vec<Option<&NominalPlan>> = rows.iter().map(|c| a.plan_for(c.cycle)).collect();
    let fits: Vec<Option<&(f64, TerrainFeatures)>> = plans
        .iter()
        .map(|p| p.and_then(|p| a.features_of(p)))
        .collect();
    let plan_f =
        |g: &dyn Fn(&NominalPlan) -> f64| Column::F64(plans.iter().map(|p| p.map(g)).collect());
    let fit_f = |g: &dyn Fn(&TerrainFeatures) -> f64| {
        Column::F64(fits.iter().map(|f| f.map(|(_, f)| g(f))).collect())
    };
    let dims = ["x_m", "z_m", "phi_rad"];
    t.add(
        "plan_valid",
        Column::Bool(plans.iter().map(|p| p.map(|p| p.valid)).collect()),
    )
    .add(
        "plan_invalid_reason",
        Column::Str(
            plans
                .iter()
                .map(|p| p.map_or(String::new(), |p| p.invalid_reason.to_string()))
                .collect(),
        ),
    )
    .add("plan_tau_s", plan_f(&|p| p.tau_s))
    .add(
        "plan_trajectory_slope_rad",
        plan_f(&|p| p.trajectory_slope_rad),
    )
    .add("plan_terrain_slope_rad", plan_f(&|p| p.terrain_slope_rad));
    for (k, dim) in dims.iter().enumerate() {
        t.add(&format!("plan_start_{dim}"), plan_f(&|p| p.dims[k].start));
        t.add(&format!("plan_goal_{dim}"), plan_f(&|p| p.dims[k].goal));
    }
    t.add(
        "plan_pattern_peak_n",
        Column::F64(
            plans
                .iter()
                .map(|p| {
                    p.and_then(|p| p.pattern.mean_n.as_slice().iter().copied().reduce(f64::max))
                })
                .collect(),
        ),
    )
    .add(
        "features_t_s",
        Column::F64(fits.iter().map(|f| f.map(|(t, _)| *t)).collect()),
    )
    .add(
        "features_valid",
        Column::Bool(fits.iter().map(|f| f.map(|(_, f)| f.valid)).collect()),
    )
    .add("features_slope_rad", fit_f(&|f| f.slope_rad))
    .add("features_max_depth_m", fit_f(&|f| f.max_depth_m))
    .add("features_line_slope", fit_f(&|f| f.line_slope))
    .add("features_line_offset_m", fit_f(&|f| f.line_offset_m))
    .add(
        "features_gaussian_amplitude_m",
        fit_f(&|f| f.gaussian_amplitude_m),
    )
    .add(
        "features_gaussian_center_m",
        fit_f(&|f| f.gaussian_center_m),
    )
    .add("features_gaussian_sigma_m", fit_f(&|f| f.gaussian_sigma_m))
    .add("features_fit_rms_m", fit_f(&|f| f.fit_rms_m))
    .add(
        "features_points_used",
        Column::I64(
            fits.iter()
                .map(|f| f.map(|(_, f)| i64::from(f.points_used)))
                .collect(),
        ),
    );
}

/// The truth sample nearest a time, on the report's 10 ms grid.
fn truth_index<'a>(a: &'a Analysis) -> impl Fn(f64) -> Option<&'a exc_report::TruthPoint> + 'a {
    let by_slot: std::collections::BTreeMap<u64, &exc_report::TruthPoint> = a
        .truth
        .iter()
        .map(|p| ((p.t_s / SAMPLE_S).round() as u64, p))
        .collect();
    move |t: f64| by_slot.get(&((t / SAMPLE_S).round() as u64)).copied()
}

fn events(log: &Log) -> Table {
    let a = &log.analysis;
    let mut t = Table::default();
    t.add("run", Column::Str(vec![log.run.clone(); a.events.len()]))
        .add(
            "t_s",
            Column::F64(a.events.iter().map(|e| Some(e.t_s)).collect()),
        )
        .add(
            "text",
            Column::Str(a.events.iter().map(|e| e.text.clone()).collect()),
        );
    t
}

fn series(log: &Log) -> Table {
    let a = &log.analysis;
    let truth_at = truth_index(a);
    let n = a.force.len();
    let finite = |v: f64| v.is_finite().then_some(v);
    let truth = |g: &dyn Fn(&exc_report::TruthPoint) -> f64| {
        Column::F64(a.force.iter().map(|p| truth_at(p.t_s).map(g)).collect())
    };
    let mut t = Table::default();
    t.add("run", Column::Str(vec![log.run.clone(); n]))
        .add(
            "t_s",
            Column::F64(a.force.iter().map(|p| Some(p.t_s)).collect()),
        )
        .add(
            "estimate_n",
            Column::F64(a.force.iter().map(|p| finite(p.estimate_n)).collect()),
        )
        .add(
            "pattern_n",
            Column::F64(a.force.iter().map(|p| Some(p.pattern_n)).collect()),
        )
        .add(
            "pattern_sd_n",
            Column::F64(a.force.iter().map(|p| Some(p.pattern_sd_n)).collect()),
        )
        .add("true_force_n", truth(&|p| p.force_n))
        .add("tip_x_m", truth(&|p| p.tip_x_m))
        .add("tip_z_m", truth(&|p| p.tip_z_m))
        .add("bucket_kg", truth(&|p| p.bucket_kg));
    t
}

pub fn main(args: Args) -> anyhow::Result<ExitCode> {
    let input = |e: String| anyhow::Error::new(InputError(e));
    let started = Instant::now();
    let strip = exc_terrain::FeatureConfig::load(&args.config.join("lidar-features.toml"))
        .map_err(input)?;
    let rated_kg = exc_model::MachineParams::load(args.config.join("excavator.toml"))
        .map_err(|e| input(e.to_string()))?
        .bucket
        .rated_load_kg;
    if let Some(m) = &args.machine
        && clean(m) != *m
    {
        return Err(input(format!(
            "--machine {m:?}: letters, digits, '-', '_' and '.' only (it names a folder)"
        )));
    }
    // Every log is read and checked before anything is written.
    let logs = args
        .logs
        .iter()
        .map(|p| read(p, args.machine.as_deref(), &strip))
        .collect::<anyhow::Result<Vec<Log>>>()?;
    let staging = args.out.join(format!(".exc-export-{}", std::process::id()));
    let result = write_all(&logs, &args.out, &staging, rated_kg);
    // Whatever happened, no half-written file stays behind.
    let _ = std::fs::remove_dir_all(&staging);
    let (rows, bytes) = result?;
    println!(
        "exported {} log(s) to {}: {} cycle(s), {} event(s), {} series row(s); {:.1} kB in {:.2} s",
        logs.len(),
        args.out.display(),
        rows[0],
        rows[1],
        rows[2],
        bytes as f64 / 1e3,
        started.elapsed().as_secs_f64()
    );
    Ok(ExitCode::SUCCESS)
}

/// Writes every table of every log into `staging`, then moves each into place.
fn write_all(
    logs: &[Log],
    out: &Path,
    staging: &Path,
    rated_kg: f64,
) -> anyhow::Result<([usize; 3], u64)> {
    std::fs::create_dir_all(staging)
        .with_context(|| format!("cannot create {}", staging.display()))?;
    let mut placed = Vec::new();
    let mut rows = [0usize; 3];
    for log in logs {
        let source = log.path.display().to_string();
        let metadata = [
            ("exc.source", source.as_str()),
            ("exc.run", log.run.as_str()),
        ];
        for (k, (table_name, table)) in [
            ("cycles", cycles(log, rated_kg)),
            ("events", events(log)),
            ("series", series(log)),
        ]
        .into_iter()
        .enumerate()
        {
            let name = format!("{table_name}-{}-{}.parquet", log.machine, log.run);
            let staged = staging.join(&name);
            table
                .write(&staged, &metadata)
                .with_context(|| format!("writing {table_name} of {source}"))?;
            rows[k] += table.rows();
            let folder = out
                .join(table_name)
                .join(format!("machine={}", log.machine));
            placed.push((staged, folder.join(format!("{}.parquet", log.run))));
        }
    }
    let mut bytes = 0;
    for (staged, target) in placed {
        if let Some(folder) = target.parent() {
            std::fs::create_dir_all(folder)
                .with_context(|| format!("cannot create {}", folder.display()))?;
        }
        bytes += std::fs::metadata(&staged)?.len();
        std::fs::rename(&staged, &target)
            .with_context(|| format!("cannot move {} to {}", staged.display(), target.display()))?;
    }
    Ok((rows, bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_become_safe_folder_and_file_names() {
        assert_eq!(clean("excavator-07"), "excavator-07");
        assert_eq!(clean("../etc/passwd"), "_.._etc_passwd");
        assert_eq!(clean("run 1/2"), "run_1_2");
        assert_eq!(clean(""), "_");
    }

    #[test]
    fn json_rows_become_typed_columns() {
        let rows = [
            serde_json::json!({"seed": 1, "family": "flat", "params": {"slope_deg": 0.0}, "ok": true, "tags": [1, 2]}),
            serde_json::json!({"seed": 2, "family": "slope", "params": {"slope_deg": 20.5}, "ok": false, "extra": 3}),
        ];
        let t = Table::from_json(&rows);
        let names: Vec<&str> = t.columns.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(
            names,
            ["family", "ok", "params__slope_deg", "seed", "tags", "extra"]
        );
        assert!(matches!(&t.columns[5].1, Column::F64(v) if v == &vec![None, Some(3.0)]));
        assert!(
            matches!(&t.columns[4].1, Column::Str(v) if v == &vec!["[1,2]".to_owned(), String::new()])
        );
        assert_eq!(t.rows(), 2);
    }

    #[test]
    fn optional_columns_keep_their_nulls() {
        let (present, levels) = optional(&[Some(1.0), None, Some(3.0)]);
        assert_eq!(present, vec![1.0, 3.0]);
        assert_eq!(levels, vec![1, 0, 1]);
    }

    #[test]
    fn a_table_is_written_as_parquet_that_reads_back() {
        use parquet::file::reader::{FileReader, SerializedFileReader};
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.parquet");
        let mut t = Table::default();
        t.add("run", Column::Str(vec!["a".into(), "b".into()]))
            .add("x", Column::F64(vec![Some(1.5), None]))
            .add("n", Column::I64(vec![None, Some(7)]))
            .add("ok", Column::Bool(vec![Some(true), None]));
        t.write(&path, &[("exc.run", "a")]).unwrap();
        let reader = SerializedFileReader::new(File::open(&path).unwrap()).unwrap();
        assert_eq!(reader.metadata().file_metadata().num_rows(), 2);
        let rows: Vec<String> = reader
            .get_row_iter(None)
            .unwrap()
            .map(|r| r.unwrap().to_string())
            .collect();
        assert_eq!(rows[0], "{run: \"a\", x: 1.5, n: null, ok: true}");
        assert_eq!(rows[1], "{run: \"b\", x: null, n: 7, ok: null}");
    }
}
