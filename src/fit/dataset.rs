//! Running many samples robustly: discovery of sample directories (or a manifest), sharding for
//! job arrays, resuming from done markers, isolating failures, and summaries.
//!
//! This module does not know how one sample is fitted: the caller passes a closure
//! `FnMut(&SampleEntry, &Path) -> Result<Figures>` that fits the sample into the given output
//! directory and returns the figures to record (errors, losses, seconds — whatever it wants).
//!
//! # Output layout
//!
//! ```text
//! OUT/<sample name>/…           whatever the closure writes
//! OUT/<sample name>/done.json   written last, atomically, when the closure succeeded
//! OUT/<sample name>/error.txt   the error (or panic) message when it failed
//! OUT/summary.json, .csv        every sample: status, error, figures
//! OUT/summary.<i>-of-<n>.json   the same for shard i of n (merged by [`merge_summaries`])
//! ```
//!
//! A sample is *done* when `OUT/<name>/done.json` exists and parses; a done sample is skipped
//! on the next run (unless [`RunOptions::rerun`]) and its figures are read back from the
//! marker into the summary. A failed sample has no marker and is retried on the next run.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::io::read_text;

/// The file that makes a directory a hopgpu sample (format in [`super::sample`]).
pub const HOPGPU_SAMPLE_FILE: &str = "sample.json";
/// The file that makes a directory a sample in published EC-fit's folder layout (EC-fit itself
/// only takes folders that hold it).
pub const ECFIT_SAMPLE_FILE: &str = "corresponding_contacts.json";
/// The marker of a finished sample, in its output directory.
pub const DONE_FILE: &str = "done.json";
/// The message of a failed sample, in its output directory.
pub const ERROR_FILE: &str = "error.txt";
/// Largest manifest read: 64 MiB.
pub const MAX_MANIFEST_BYTES: u64 = 64 << 20;

/// Which format a sample directory is in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SampleKind {
    /// hopgpu's format: the directory holds `sample.json`.
    Hopgpu,
    /// Published EC-fit's folder layout: the directory holds `corresponding_contacts.json`.
    EcFit,
}

impl SampleKind {
    /// The kind of `dir`, or `None` when it is not a sample directory. A directory holding
    /// both files is a hopgpu sample (hopgpu's own format wins).
    pub fn of(dir: &Path) -> Option<SampleKind> {
        if dir.join(HOPGPU_SAMPLE_FILE).is_file() {
            Some(SampleKind::Hopgpu)
        } else if dir.join(ECFIT_SAMPLE_FILE).is_file() {
            Some(SampleKind::EcFit)
        } else {
            None
        }
    }
}

/// One sample of a dataset.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SampleEntry {
    /// The sample's name: its directory's name, and the name of its output directory.
    pub name: String,
    /// The sample's directory.
    pub dir: PathBuf,
    /// Its format.
    pub kind: SampleKind,
    /// Its position in the whole (unsharded) dataset, 0-based.
    pub index: usize,
}

/// Shard `index` of `count`: the samples whose position k in the dataset has
/// `k % count == index`.
///
/// Meant for job arrays: with SLURM's `#SBATCH --array=0-7`, each task takes shard
/// `SLURM_ARRAY_TASK_ID` of `SLURM_ARRAY_TASK_COUNT` (e.g. `Shard::parse` of
/// `"$SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT"`, or [`Dataset::shard`]`(id, 8)`): the tasks
/// get disjoint parts of the dataset and together cover every sample exactly once. The array
/// must be numbered 0..count with step 1. Each shard writes `summary.<i>-of-<n>.json/csv`,
/// so shards sharing one output directory do not clobber each other; [`merge_summaries`]
/// joins them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// 0-based, below `count`.
    pub index: usize,
    /// How many shards the dataset is cut into, at least 1.
    pub count: usize,
}

impl Shard {
    /// Shard `index` of `count`; an error unless `index < count`.
    pub fn new(index: usize, count: usize) -> Result<Shard> {
        if count == 0 {
            return Err(Error::Invalid(
                "shard: the number of shards must be at least 1".into(),
            ));
        }
        if index >= count {
            return Err(Error::Invalid(format!(
                "shard {index}/{count}: the shard index is 0-based and must be below the number \
                 of shards ({count}), e.g. 0/{count} to {}/{count}",
                count - 1
            )));
        }
        Ok(Shard { index, count })
    }

    /// Parses `"I/N"` (e.g. `"3/8"`: the fourth of eight shards).
    pub fn parse(s: &str) -> Result<Shard> {
        let bad = |why: &str| {
            Error::Invalid(format!(
                "shard `{s}`: {why}; expected I/N with 0-based I < N, e.g. 3/8"
            ))
        };
        let (i, n) = s.trim().split_once('/').ok_or_else(|| bad("no `/`"))?;
        let num = |x: &str, what: &str| {
            x.trim()
                .parse::<usize>()
                .map_err(|_| bad(&format!("{what} `{x}` is not a whole number")))
        };
        let (i, n) = (num(i, "I")?, num(n, "N")?);
        if n == 0 {
            return Err(bad("N must be at least 1"));
        }
        if i >= n {
            return Err(bad(&format!("I = {i} is not below N = {n}")));
        }
        Ok(Shard { index: i, count: n })
    }

    /// Whether the sample at position `k` of the whole dataset belongs to this shard.
    pub fn contains(&self, k: usize) -> bool {
        k % self.count == self.index
    }

    /// `"<i>-of-<n>"`, as in the shard's summary file names.
    pub fn tag(&self) -> String {
        format!("{}-of-{}", self.index, self.count)
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// A list of samples to run, in order.
#[derive(Clone, Debug, Default)]
pub struct Dataset {
    /// The samples, in dataset order (a shard keeps the order of the whole dataset).
    pub samples: Vec<SampleEntry>,
    /// The shard this list was cut to, if any.
    pub shard: Option<Shard>,
}

/// The name of a sample directory: its last component, as UTF-8.
fn dir_name(dir: &Path) -> Result<String> {
    let name = dir.file_name().ok_or_else(|| {
        Error::Invalid(format!(
            "sample directory {} has no name (a path ending in `..` or a root cannot name an \
             output directory)",
            dir.display()
        ))
    })?;
    let name = name.to_str().ok_or_else(|| {
        Error::Invalid(format!(
            "sample directory {}: the name is not UTF-8 and cannot go into the summary",
            dir.display()
        ))
    })?;
    if name.starts_with("summary.") {
        return Err(Error::Invalid(format!(
            "sample directory {}: names starting with `summary.` are reserved for the summary \
             files of the output directory",
            dir.display()
        )));
    }
    Ok(name.to_string())
}

impl Dataset {
    /// Lists the sample directories directly under `dir`, in sorted name order: a directory is
    /// a sample if it holds `sample.json` ([`SampleKind::Hopgpu`]) or
    /// `corresponding_contacts.json` ([`SampleKind::EcFit`]); other entries are ignored.
    /// Symbolic links to directories are followed. An error if `dir` cannot be read, or if it
    /// holds no samples but is a sample itself (pass its parent).
    pub fn discover(dir: impl AsRef<Path>) -> Result<Dataset> {
        let dir = dir.as_ref();
        let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
        let mut found = Vec::new();
        for entry in entries {
            let entry = entry.map_err(|e| Error::io(dir, e))?;
            let path = entry.path();
            if !path.is_dir() {
                continue;
            }
            let Some(kind) = SampleKind::of(&path) else {
                continue;
            };
            found.push((dir_name(&path)?, path, kind));
        }
        if found.is_empty() && SampleKind::of(dir).is_some() {
            return Err(Error::Invalid(format!(
                "{} is itself a sample directory, not a directory of samples: pass its parent",
                dir.display()
            )));
        }
        found.sort_by(|a, b| a.0.cmp(&b.0));
        Ok(Dataset {
            samples: found
                .into_iter()
                .enumerate()
                .map(|(index, (name, dir, kind))| SampleEntry {
                    name,
                    dir,
                    kind,
                    index,
                })
                .collect(),
            shard: None,
        })
    }

    /// Reads a manifest: a text file with one sample directory per line, relative to the
    /// manifest's directory or absolute. Blank lines and lines whose first non-blank character
    /// is `#` are ignored (a `#` later in a line is part of the path); surrounding whitespace
    /// is trimmed. The samples keep the manifest's order. Errors name the manifest and the
    /// line: a directory that does not exist or is not a sample, or two samples with the same
    /// name (they would share an output directory).
    pub fn from_manifest(file: impl AsRef<Path>) -> Result<Dataset> {
        let file = file.as_ref();
        let text = read_text(file, MAX_MANIFEST_BYTES)?;
        let base = file.parent().unwrap_or(Path::new(""));
        let at = |line: usize, msg: String| {
            Error::format(file.display().to_string(), format!("line {line}: {msg}"))
        };
        let mut samples: Vec<SampleEntry> = Vec::new();
        let mut lines_of: BTreeMap<String, usize> = BTreeMap::new();
        for (i, raw) in text.lines().enumerate() {
            let line = i + 1;
            let s = raw.trim();
            if s.is_empty() || s.starts_with('#') {
                continue;
            }
            let given = Path::new(s);
            let dir = if given.is_absolute() {
                given.to_path_buf()
            } else {
                base.join(given)
            };
            if !dir.is_dir() {
                let what = if dir.exists() {
                    "is not a directory"
                } else {
                    "does not exist"
                };
                return Err(at(
                    line,
                    format!("sample directory {} {what}", dir.display()),
                ));
            }
            let kind = SampleKind::of(&dir).ok_or_else(|| {
                at(
                    line,
                    format!(
                        "{} is not a sample directory (it holds neither {HOPGPU_SAMPLE_FILE} \
                         nor {ECFIT_SAMPLE_FILE})",
                        dir.display()
                    ),
                )
            })?;
            let name = dir_name(&dir).map_err(|e| at(line, e.to_string()))?;
            if let Some(first) = lines_of.insert(name.clone(), line) {
                return Err(at(
                    line,
                    format!(
                        "sample name `{name}` is also on line {first}: two samples would share \
                         the output directory OUT/{name}"
                    ),
                ));
            }
            samples.push(SampleEntry {
                name,
                dir,
                kind,
                index: samples.len(),
            });
        }
        Ok(Dataset {
            samples,
            shard: None,
        })
    }

    /// The samples of shard `index` of `count` (see [`Shard`]): those at positions k with
    /// `k % count == index`, in order. An error for an invalid shard or a dataset that was
    /// already sharded.
    pub fn shard(&self, index: usize, count: usize) -> Result<Dataset> {
        let shard = Shard::new(index, count)?;
        if let Some(s) = self.shard {
            return Err(Error::Invalid(format!(
                "shard {shard}: the dataset is already shard {s}; shard the whole dataset"
            )));
        }
        Ok(Dataset {
            samples: self
                .samples
                .iter()
                .filter(|e| shard.contains(e.index))
                .cloned()
                .collect(),
            shard: Some(shard),
        })
    }

    /// How many samples the list holds.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Whether the list is empty.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }
}

/// Names a figure may not take: they are the fixed columns of `summary.csv`.
pub const RESERVED_FIGURE_NAMES: [&str; 5] = ["name", "status", "seconds", "best_init", "error"];

/// What one sample's fit reports: a few fixed fields and an ordered map of named numbers that
/// the caller chooses (errors in mm, losses, IoU, …). Non-finite numbers are kept: they are
/// written to JSON as the strings `"NaN"`, `"inf"` and `"-inf"` and read back as such.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Figures {
    /// Seconds the fit took. When the closure leaves it `None`, the runner fills in the wall
    /// time it measured around the closure.
    #[serde(default, with = "real_opt")]
    pub seconds: Option<f64>,
    /// The name of the best initialisation, if the fit has one.
    #[serde(default)]
    pub best_init: Option<String>,
    /// The named figures, in name order.
    #[serde(default, with = "real_map")]
    pub values: BTreeMap<String, f64>,
}

impl Figures {
    /// No figures.
    pub fn new() -> Figures {
        Figures::default()
    }

    /// `self` with figure `name` set to `value`.
    pub fn with(mut self, name: impl Into<String>, value: f64) -> Figures {
        self.values.insert(name.into(), value);
        self
    }

    /// The value of figure `name`, if present.
    pub fn get(&self, name: &str) -> Option<f64> {
        self.values.get(name).copied()
    }

    /// An error naming the figure when a name is empty, has surrounding whitespace or is one
    /// of [`RESERVED_FIGURE_NAMES`].
    pub fn validate(&self) -> Result<()> {
        for name in self.values.keys() {
            if name.trim().is_empty() || name.trim() != name {
                return Err(Error::Invalid(format!(
                    "figure name `{name}` is empty or has surrounding whitespace"
                )));
            }
            if RESERVED_FIGURE_NAMES.contains(&name.as_str()) {
                return Err(Error::Invalid(format!(
                    "figure name `{name}` is reserved for a fixed column of the summary ({})",
                    RESERVED_FIGURE_NAMES.join(", ")
                )));
            }
        }
        Ok(())
    }
}

/// A number as JSON: finite ones as numbers, others as `"NaN"`, `"inf"`, `"-inf"`.
fn real_to_json(x: f64) -> serde_json::Value {
    match serde_json::Number::from_f64(x) {
        Some(n) => serde_json::Value::Number(n),
        None => serde_json::Value::String(format!("{x}")),
    }
}

fn real_from_json<E: serde::de::Error>(v: &serde_json::Value) -> std::result::Result<f64, E> {
    match v {
        serde_json::Value::Number(n) => n
            .as_f64()
            .ok_or_else(|| E::custom(format!("{n} is not a number hopgpu can read"))),
        serde_json::Value::String(s) if matches!(s.as_str(), "NaN" | "inf" | "-inf") => {
            Ok(s.parse().unwrap_or(f64::NAN))
        }
        serde_json::Value::Null => Ok(f64::NAN),
        other => Err(E::custom(format!(
            "expected a number, \"NaN\", \"inf\" or \"-inf\", got {other}"
        ))),
    }
}

mod real_opt {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(x: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
        x.map(super::real_to_json).serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
        match Option::<serde_json::Value>::deserialize(d)? {
            None | Some(serde_json::Value::Null) => Ok(None),
            Some(v) => super::real_from_json(&v).map(Some),
        }
    }
}

mod real_map {
    use std::collections::BTreeMap;

    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(m: &BTreeMap<String, f64>, s: S) -> Result<S::Ok, S::Error> {
        m.iter()
            .map(|(k, &v)| (k, super::real_to_json(v)))
            .collect::<BTreeMap<_, _>>()
            .serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<BTreeMap<String, f64>, D::Error> {
        BTreeMap::<String, serde_json::Value>::deserialize(d)?
            .into_iter()
            .map(|(k, v)| super::real_from_json(&v).map(|x| (k, x)))
            .collect()
    }
}

/// What became of a sample in a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// Fitted in this run; `done.json` was written.
    Done,
    /// Done in an earlier run (its `done.json` parses); not fitted again.
    Skipped,
    /// The closure returned an error or panicked, or its results could not be recorded;
    /// `error.txt` holds the message and the sample is retried on the next run.
    Failed,
    /// Not reached yet: only in the summaries written while a run is under way, so that a
    /// killed job's summary says what it did not get to.
    Pending,
}

impl Status {
    /// `"done"`, `"skipped"`, `"failed"` or `"pending"`.
    pub fn name(self) -> &'static str {
        match self {
            Status::Done => "done",
            Status::Skipped => "skipped",
            Status::Failed => "failed",
            Status::Pending => "pending",
        }
    }
}

/// One sample's line of the summary.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SampleRecord {
    /// The sample's name (its output directory's name).
    pub name: String,
    /// Its position in the whole (unsharded) dataset.
    pub index: usize,
    /// Its format.
    pub kind: SampleKind,
    /// What became of it.
    pub status: Status,
    /// The error or panic message of a failed sample.
    pub error: Option<String>,
    /// Its figures: this run's for a done sample, those of its `done.json` for a skipped one.
    pub figures: Option<Figures>,
}

/// The record a sample's `done.json` holds.
#[derive(Debug, Serialize, Deserialize)]
struct DoneMarker {
    name: String,
    figures: Figures,
}

/// A run's or a merge's summary: every sample of the run (or of all shards), in dataset order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// The shard this summary covers; `None` for a whole dataset or a merge.
    pub shard: Option<Shard>,
    /// In a merge, the shards (of `shard_count`) that had no summary file.
    #[serde(default)]
    pub missing_shards: Vec<usize>,
    /// Every sample.
    pub samples: Vec<SampleRecord>,
}

impl Summary {
    /// How many samples have status `s`.
    pub fn count(&self, s: Status) -> usize {
        self.samples.iter().filter(|r| r.status == s).count()
    }

    /// The summary as JSON (pretty-printed).
    pub fn to_json(&self) -> String {
        // Only strings, integers and already JSON-safe numbers: this cannot fail.
        serde_json::to_string_pretty(self).unwrap_or_default()
    }

    /// Every figure name that appears in any sample, sorted.
    pub fn figure_names(&self) -> Vec<String> {
        let names: BTreeSet<&String> = self
            .samples
            .iter()
            .filter_map(|r| r.figures.as_ref())
            .flat_map(|f| f.values.keys())
            .collect();
        names.into_iter().cloned().collect()
    }

    /// The summary as CSV (RFC 4180: CRLF line ends, fields with a comma, quote, CR or LF
    /// quoted, quotes doubled): a header, then one row per sample. Columns: `name`, `status`,
    /// `seconds`, `best_init`, every figure name of any sample in sorted order, `error`. A
    /// sample without a figure has an empty cell; numbers are written so that they read back
    /// exactly (`NaN`, `inf`, `-inf` for the non-finite).
    pub fn to_csv(&self) -> String {
        let figures = self.figure_names();
        let mut out = String::new();
        let mut row = |cells: Vec<String>| {
            let cells: Vec<String> = cells.iter().map(|c| csv_field(c)).collect();
            out.push_str(&cells.join(","));
            out.push_str("\r\n");
        };
        let mut header: Vec<String> = ["name", "status", "seconds", "best_init"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        header.extend(figures.iter().cloned());
        header.push("error".into());
        row(header);
        for r in &self.samples {
            let f = r.figures.as_ref();
            let mut cells = vec![
                r.name.clone(),
                r.status.name().to_string(),
                f.and_then(|f| f.seconds)
                    .map_or_else(String::new, |x| x.to_string()),
                f.and_then(|f| f.best_init.clone()).unwrap_or_default(),
            ];
            cells.extend(figures.iter().map(|n| {
                f.and_then(|f| f.get(n))
                    .map_or_else(String::new, |x| x.to_string())
            }));
            cells.push(r.error.clone().unwrap_or_default());
            row(cells);
        }
        out
    }

    /// Writes `<stem>.json` and `<stem>.csv` into `dir`, each atomically.
    fn write(&self, dir: &Path, stem: &str) -> Result<()> {
        write_atomic(&dir.join(format!("{stem}.json")), self.to_json().as_bytes())?;
        write_atomic(&dir.join(format!("{stem}.csv")), self.to_csv().as_bytes())
    }
}

/// One CSV field, quoted when RFC 4180 requires it.
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\r', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// Writes `path` so that it is either its old content or all of the new: into a temporary
/// file in the same directory, flushed, then renamed over `path`.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("file");
    let tmp = path.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
    let written = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()
    })();
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(&tmp, e));
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(path, e)
    })
}

/// Removes `path` if it exists.
fn remove_if_present(path: &Path) -> Result<()> {
    match std::fs::remove_file(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(Error::io(path, e)),
        _ => Ok(()),
    }
}

/// The figures of the sample whose output directory is `dir`, if it is done: `done.json`
/// exists and parses. A marker that does not parse counts as not done (the sample is run
/// again and the marker rewritten).
pub fn read_done(dir: &Path) -> Option<Figures> {
    let path = dir.join(DONE_FILE);
    if !path.is_file() {
        return None;
    }
    let text = read_text(&path, crate::io::MAX_JSON_FILE_BYTES).ok()?;
    serde_json::from_str::<DoneMarker>(&text)
        .ok()
        .map(|m| m.figures)
}

/// How a run treats earlier results.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Fit every sample again, ignoring `done.json` markers (each sample's marker is removed
    /// before it is fitted, so that a killed rerun never leaves a marker over partial output).
    pub rerun: bool,
}

/// A report after every sample of a run.
#[derive(Clone, Debug)]
pub struct RunProgress<'a> {
    /// The sample just finished (done, skipped or failed).
    pub sample: &'a SampleRecord,
    /// Samples finished so far in this run, skipped ones included.
    pub finished: usize,
    /// Samples of this run (of the shard, if the dataset is one).
    pub total: usize,
    /// Samples skipped so far (done in an earlier run).
    pub skipped: usize,
    /// Samples failed so far.
    pub failed: usize,
    /// Seconds since the run started.
    pub elapsed_s: f64,
    /// Estimated seconds left: the mean wall time of the samples fitted so far in this run
    /// (done or failed; skipped ones take no time) times the samples still to fit. `None`
    /// until one sample was fitted while some remain; `Some(0.0)` when none remain.
    pub eta_s: Option<f64>,
}

/// `seconds` as a person reads a remaining time: `"1 h 02 min"`, `"3 min 20 s"`, `"12 s"`
/// (rounded to the shown unit; `"?"` for a negative or non-finite number).
pub fn format_eta(seconds: f64) -> String {
    if !(seconds.is_finite() && seconds >= 0.0) {
        return "?".into();
    }
    let s = seconds.round() as u64;
    if s < 60 {
        format!("{s} s")
    } else if s < 3600 {
        format!("{} min {:02} s", s / 60, s % 60)
    } else {
        let minutes = (s + 30) / 60;
        format!("{} h {:02} min", minutes / 60, minutes % 60)
    }
}

/// The message of a panic payload.
fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "(a panic without a message)".to_string()
    }
}

impl Dataset {
    /// The stem of this dataset's summary files: `summary`, or `summary.<i>-of-<n>` for a
    /// shard.
    pub fn summary_stem(&self) -> String {
        match self.shard {
            Some(s) => format!("summary.{}", s.tag()),
            None => "summary".into(),
        }
    }

    /// Fits every sample with `fit`, into `out/<sample name>/`, and writes the summary.
    ///
    /// * Samples whose `done.json` parses are skipped (unless `opts.rerun`); their figures are
    ///   read from it.
    /// * `fit(entry, dir)` gets the sample and its output directory (created beforehand). On
    ///   success, `done.json` (the name and figures) is written last and atomically and a
    ///   stale `error.txt` removed. When it returns an error or panics, the message goes to
    ///   `error.txt` and into the summary, and the run goes on with the next sample. Panics
    ///   are caught (`catch_unwind`, so not under `panic = "abort"`); the process's panic hook
    ///   still runs and may print. Figures that fail [`Figures::validate`] also fail the
    ///   sample. Nothing outside `out/<sample name>/` of the sample being
    ///   fitted and the summary files is written.
    /// * The summary (`summary.json`/`.csv`, or `summary.<i>-of-<n>.*` for a shard) is written
    ///   before the first fit, with not-yet-fitted samples `pending`, rewritten after every
    ///   fitted sample and at the end, each time atomically.
    /// * `progress` is called after every sample, skipped ones included.
    ///
    /// Errors only for what stops the whole run: `out` cannot be created or a summary cannot
    /// be written. A sample whose results cannot be recorded is a failed sample.
    pub fn run<F>(
        &self,
        out: impl AsRef<Path>,
        opts: &RunOptions,
        mut fit: F,
        progress: &mut dyn FnMut(&RunProgress),
    ) -> Result<Summary>
    where
        F: FnMut(&SampleEntry, &Path) -> Result<Figures>,
    {
        let out = out.as_ref();
        let start = std::time::Instant::now();
        std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
        let stem = self.summary_stem();
        let done: Vec<Option<Figures>> = self
            .samples
            .iter()
            .map(|e| {
                if opts.rerun {
                    None
                } else {
                    read_done(&out.join(&e.name))
                }
            })
            .collect();
        let mut summary = Summary {
            shard: self.shard,
            missing_shards: Vec::new(),
            samples: self
                .samples
                .iter()
                .zip(&done)
                .map(|(e, d)| SampleRecord {
                    name: e.name.clone(),
                    index: e.index,
                    kind: e.kind,
                    status: if d.is_some() {
                        Status::Skipped
                    } else {
                        Status::Pending
                    },
                    error: None,
                    figures: d.clone(),
                })
                .collect(),
        };
        summary.write(out, &stem)?;
        let to_fit = done.iter().filter(|d| d.is_none()).count();
        let (mut fitted, mut fit_seconds, mut skipped, mut failed) = (0usize, 0.0f64, 0, 0);
        for (k, entry) in self.samples.iter().enumerate() {
            if summary.samples[k].status == Status::Skipped {
                skipped += 1;
            } else {
                let (result, seconds) = fit_one(entry, &out.join(&entry.name), &mut fit);
                fitted += 1;
                fit_seconds += seconds;
                let rec = &mut summary.samples[k];
                match result {
                    Ok(figures) => {
                        rec.status = Status::Done;
                        rec.figures = Some(figures);
                    }
                    Err(message) => {
                        failed += 1;
                        rec.status = Status::Failed;
                        rec.error = Some(message);
                    }
                }
                summary.write(out, &stem)?;
            }
            let remaining = to_fit - fitted;
            let eta_s = if remaining == 0 {
                Some(0.0)
            } else if fitted == 0 {
                None
            } else {
                Some(fit_seconds / fitted as f64 * remaining as f64)
            };
            progress(&RunProgress {
                sample: &summary.samples[k],
                finished: k + 1,
                total: self.samples.len(),
                skipped,
                failed,
                elapsed_s: start.elapsed().as_secs_f64(),
                eta_s,
            });
        }
        summary.write(out, &stem)?;
        Ok(summary)
    }
}

/// Fits one sample into `dir` and records the outcome there: the figures (with `done.json`
/// written) or the failure's message (with `error.txt` written, when it can be). Also returns
/// the wall seconds of the closure.
fn fit_one<F>(
    entry: &SampleEntry,
    dir: &Path,
    fit: &mut F,
) -> (std::result::Result<Figures, String>, f64)
where
    F: FnMut(&SampleEntry, &Path) -> Result<Figures>,
{
    let mut seconds = 0.0;
    let outcome = (|| -> std::result::Result<Figures, String> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e).to_string())?;
        // A marker over output that is about to be replaced would lie if the run is killed.
        remove_if_present(&dir.join(DONE_FILE)).map_err(|e| e.to_string())?;
        let t0 = std::time::Instant::now();
        let caught = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| fit(entry, dir)));
        seconds = t0.elapsed().as_secs_f64();
        let mut figures = match caught {
            Ok(Ok(f)) => f,
            Ok(Err(e)) => return Err(e.to_string()),
            Err(payload) => return Err(format!("panicked: {}", panic_message(&*payload))),
        };
        figures.validate().map_err(|e| e.to_string())?;
        figures.seconds.get_or_insert(seconds);
        let marker = DoneMarker {
            name: entry.name.clone(),
            figures,
        };
        let text = serde_json::to_string_pretty(&marker).unwrap_or_default();
        write_atomic(&dir.join(DONE_FILE), text.as_bytes())
            .and_then(|()| remove_if_present(&dir.join(ERROR_FILE)))
            .map_err(|e| format!("the fit succeeded but its results could not be recorded: {e}"))?;
        Ok(marker.figures)
    })();
    (outcome.map_err(|m| note_error(dir, &m)), seconds)
}

/// Writes `message` to `dir/error.txt`; returns the message, with a note if that failed.
fn note_error(dir: &Path, message: &str) -> String {
    match write_atomic(&dir.join(ERROR_FILE), format!("{message}\n").as_bytes()) {
        Ok(()) => message.to_string(),
        Err(e) => format!("{message} (and {ERROR_FILE} could not be written: {e})"),
    }
}

/// The shard of a file named `summary.<i>-of-<n>.json`, if it is one.
fn shard_of_summary_file(name: &str) -> Option<Shard> {
    let tag = name.strip_prefix("summary.")?.strip_suffix(".json")?;
    let (i, n) = tag.split_once("-of-")?;
    let all_digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    if !(all_digits(i) && all_digits(n)) {
        return None;
    }
    Shard::new(i.parse().ok()?, n.parse().ok()?).ok()
}

/// Merges every shard summary in `out_dir` (`summary.<i>-of-<n>.json`, as written by
/// [`Dataset::run`] on shards) into `summary.json` and `summary.csv` there, the samples in
/// dataset order, and returns the merged summary. Shards without a summary file yet are
/// listed in [`Summary::missing_shards`] (the merge is partial, not an error).
///
/// Errors name the files: none found, files of different shard counts (stale files of an
/// earlier cut), a file that does not parse or whose content is of another shard than its
/// name, and a sample that appears in two shards.
pub fn merge_summaries(out_dir: impl AsRef<Path>) -> Result<Summary> {
    let dir = out_dir.as_ref();
    let mut files: Vec<(Shard, PathBuf)> = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
        let entry = entry.map_err(|e| Error::io(dir, e))?;
        let name = entry.file_name();
        if let Some(shard) = name.to_str().and_then(shard_of_summary_file) {
            files.push((shard, entry.path()));
        }
    }
    files.sort_by_key(|(s, _)| (s.count, s.index));
    let Some((first, first_path)) = files.first().cloned() else {
        return Err(Error::Invalid(format!(
            "{}: no shard summaries (summary.<i>-of-<n>.json) to merge",
            dir.display()
        )));
    };
    if let Some((_, other)) = files.iter().find(|(s, _)| s.count != first.count) {
        return Err(Error::Invalid(format!(
            "{} and {} come from different shard counts: remove the stale summaries of the \
             earlier cut before merging",
            first_path.display(),
            other.display()
        )));
    }
    let mut samples: Vec<SampleRecord> = Vec::new();
    let mut seen: BTreeMap<String, PathBuf> = BTreeMap::new();
    let mut present = BTreeSet::new();
    for (shard, path) in &files {
        let text = read_text(path, crate::io::MAX_JSON_FILE_BYTES)?;
        let s: Summary = serde_json::from_str(&text)
            .map_err(|e| Error::format(path.display().to_string(), e.to_string()))?;
        if s.shard != Some(*shard) {
            return Err(Error::format(
                path.display().to_string(),
                format!(
                    "the file's name says shard {shard} but it holds the summary of {}",
                    s.shard
                        .map_or("the whole dataset".to_string(), |x| format!("shard {x}"))
                ),
            ));
        }
        present.insert(shard.index);
        for r in s.samples {
            if let Some(other) = seen.insert(r.name.clone(), path.clone()) {
                return Err(Error::format(
                    path.display().to_string(),
                    format!(
                        "sample `{}` is also in {}: the shards overlap",
                        r.name,
                        other.display()
                    ),
                ));
            }
            samples.push(r);
        }
    }
    samples.sort_by_key(|r| r.index);
    let merged = Summary {
        shard: None,
        missing_shards: (0..first.count).filter(|i| !present.contains(i)).collect(),
        samples,
    };
    merged.write(dir, "summary")?;
    Ok(merged)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    /// A fresh, empty directory under the system's temporary directory.
    fn tmp(name: &str) -> PathBuf {
        static N: AtomicUsize = AtomicUsize::new(0);
        let dir = std::env::temp_dir().join(format!(
            "hopgpu-dataset-{}-{}-{name}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    /// Makes `root/name` a sample directory of `kind`.
    fn sample(root: &Path, name: &str, kind: SampleKind) -> PathBuf {
        let d = root.join(name);
        std::fs::create_dir_all(&d).unwrap();
        let file = match kind {
            SampleKind::Hopgpu => HOPGPU_SAMPLE_FILE,
            SampleKind::EcFit => ECFIT_SAMPLE_FILE,
        };
        std::fs::write(d.join(file), "{}").unwrap();
        d
    }

    fn names(d: &Dataset) -> Vec<&str> {
        d.samples.iter().map(|e| e.name.as_str()).collect()
    }

    #[test]
    fn discover_finds_both_kinds_in_sorted_order_and_ignores_other_entries() {
        let root = tmp("discover");
        sample(&root, "b_ecfit", SampleKind::EcFit);
        sample(&root, "a_hop", SampleKind::Hopgpu);
        sample(&root, "c_both", SampleKind::EcFit);
        std::fs::write(root.join("c_both").join(HOPGPU_SAMPLE_FILE), "{}").unwrap();
        // Not samples: an empty directory, one with another JSON file, a directory named like
        // the marker file, and a plain file named like a sample file.
        std::fs::create_dir_all(root.join("0_empty")).unwrap();
        std::fs::create_dir_all(root.join("d_other")).unwrap();
        std::fs::write(root.join("d_other").join("params.json"), "{}").unwrap();
        std::fs::create_dir_all(root.join("e_fake").join(HOPGPU_SAMPLE_FILE)).unwrap();
        std::fs::write(
            root.join(HOPGPU_SAMPLE_FILE.replace(".json", "_x.json")),
            "",
        )
        .unwrap();
        let d = Dataset::discover(&root).unwrap();
        assert_eq!(names(&d), ["a_hop", "b_ecfit", "c_both"]);
        let kinds: Vec<_> = d.samples.iter().map(|e| e.kind).collect();
        assert_eq!(
            kinds,
            [SampleKind::Hopgpu, SampleKind::EcFit, SampleKind::Hopgpu]
        );
        let idx: Vec<_> = d.samples.iter().map(|e| e.index).collect();
        assert_eq!(idx, [0, 1, 2]);
        assert_eq!(d.samples[1].dir, root.join("b_ecfit"));
        // A sample directory passed by mistake: an error saying so.
        let e = Dataset::discover(root.join("a_hop"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("itself a sample") && e.contains("a_hop"), "{e}");
        // A missing directory: an error naming it.
        let e = Dataset::discover(root.join("nope"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("nope"), "{e}");
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn manifest_reads_relative_and_absolute_lines_and_skips_comments() {
        let root = tmp("manifest");
        let data = root.join("data");
        sample(&data, "s2", SampleKind::Hopgpu);
        sample(&data, "s1", SampleKind::EcFit);
        let abs = sample(&root, "elsewhere", SampleKind::Hopgpu);
        let m = root.join("list.txt");
        std::fs::write(
            &m,
            format!(
                "# a comment\n\n  data/s2  \r\n   # indented comment\ndata/s1\n{}\n",
                abs.display()
            ),
        )
        .unwrap();
        let d = Dataset::from_manifest(&m).unwrap();
        // The manifest's order, not sorted.
        assert_eq!(names(&d), ["s2", "s1", "elsewhere"]);
        assert_eq!(d.samples[0].dir, root.join("data/s2"));
        assert_eq!(d.samples[1].kind, SampleKind::EcFit);
        assert_eq!(d.samples[2].dir, abs);
        assert_eq!(d.samples[2].index, 2);
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn manifest_errors_name_the_manifest_and_the_line() {
        let root = tmp("manifest-errors");
        sample(&root, "ok", SampleKind::Hopgpu);
        std::fs::create_dir_all(root.join("plain")).unwrap();
        sample(&root.join("other"), "ok", SampleKind::EcFit);
        let m = root.join("m.txt");
        let check = |text: &str, want: &[&str]| {
            std::fs::write(&m, text).unwrap();
            let e = Dataset::from_manifest(&m).unwrap_err().to_string();
            assert!(e.contains("m.txt"), "{e}");
            for w in want {
                assert!(e.contains(w), "`{w}` not in: {e}");
            }
        };
        check(
            "# header\nok\n\nmissing_dir\n",
            &["line 4", "missing_dir", "does not exist"],
        );
        check("plain\n", &["line 1", "not a sample directory"]);
        check("ok\nother/ok\n", &["line 2", "line 1", "`ok`"]);
        check("ok/sample.json\n", &["line 1", "not a directory"]);
        let e = Dataset::from_manifest(root.join("absent.txt"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("absent.txt"), "{e}");
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn shard_parse_accepts_i_of_n_and_refuses_the_rest() {
        assert_eq!(Shard::parse("3/8").unwrap(), Shard { index: 3, count: 8 });
        assert_eq!(
            Shard::parse(" 0 / 1 ").unwrap(),
            Shard { index: 0, count: 1 }
        );
        for bad in ["8/8", "9/8", "0/0", "3", "a/8", "3/b", "-1/8", "3/8/2", ""] {
            let e = Shard::parse(bad).unwrap_err().to_string();
            assert!(e.contains("shard") && e.contains("I/N"), "{bad}: {e}");
        }
        assert!(Shard::new(2, 2).is_err());
        assert_eq!(Shard::new(1, 4).unwrap().tag(), "1-of-4");
        assert_eq!(Shard::new(1, 4).unwrap().to_string(), "1/4");
    }

    #[test]
    fn shards_partition_every_sample_exactly_once() {
        let d = Dataset {
            samples: (0..23)
                .map(|i| SampleEntry {
                    name: format!("s{i:02}"),
                    dir: PathBuf::from(format!("/x/s{i:02}")),
                    kind: SampleKind::Hopgpu,
                    index: i,
                })
                .collect(),
            shard: None,
        };
        for n in [1, 2, 3, 7, 23, 30] {
            let mut seen = vec![0usize; d.len()];
            for i in 0..n {
                let s = d.shard(i, n).unwrap();
                assert_eq!(s.shard, Some(Shard { index: i, count: n }));
                for e in &s.samples {
                    assert_eq!(e.index % n, i);
                    seen[e.index] += 1;
                }
                // Dataset order is kept.
                assert!(s.samples.windows(2).all(|w| w[0].index < w[1].index));
                // A shard of a shard is refused.
                assert!(s.shard(0, 1).is_err());
            }
            assert!(seen.iter().all(|&c| c == 1), "n = {n}: {seen:?}");
        }
        assert!(d.shard(3, 3).is_err());
    }

    /// A dataset of hopgpu samples `names` under a fresh directory.
    fn dataset(tag: &str, names: &[&str]) -> (PathBuf, Dataset) {
        let root = tmp(tag);
        for n in names {
            sample(&root.join("data"), n, SampleKind::Hopgpu);
        }
        let d = Dataset::discover(root.join("data")).unwrap();
        (root, d)
    }

    /// A closure that writes a result file and reports one figure, failing for names in
    /// `fail` and panicking for names in `panic`; it logs the names it was called with.
    fn fitter<'a>(
        calls: &'a mut Vec<String>,
        fail: &'a [&str],
        panic: &'a [&str],
    ) -> impl FnMut(&SampleEntry, &Path) -> Result<Figures> + 'a {
        move |e, dir| {
            calls.push(e.name.clone());
            assert!(dir.is_dir(), "the output directory is made beforehand");
            std::fs::write(dir.join("result.txt"), &e.name).unwrap();
            if fail.contains(&e.name.as_str()) {
                return Err(Error::Invalid(format!("{} has no contacts", e.name)));
            }
            if panic.contains(&e.name.as_str()) {
                panic!("index out of bounds in {}", e.name);
            }
            Ok(Figures::new().with("mpjpe_mm", e.index as f64 + 0.5))
        }
    }

    fn statuses(s: &Summary) -> Vec<(&str, Status)> {
        s.samples
            .iter()
            .map(|r| (r.name.as_str(), r.status))
            .collect()
    }

    #[test]
    fn a_failing_and_a_panicking_sample_do_not_stop_the_others() {
        let (root, d) = dataset("isolation", &["a", "b", "c", "d"]);
        let out = root.join("out");
        let mut calls = Vec::new();
        let mut reports = Vec::new();
        let s = d
            .run(
                &out,
                &RunOptions::default(),
                fitter(&mut calls, &["b"], &["c"]),
                &mut |p| reports.push((p.sample.name.clone(), p.finished, p.total, p.failed)),
            )
            .unwrap();
        assert_eq!(calls, ["a", "b", "c", "d"]);
        use Status::*;
        assert_eq!(
            statuses(&s),
            [("a", Done), ("b", Failed), ("c", Failed), ("d", Done)]
        );
        let err = |n: &str| std::fs::read_to_string(out.join(n).join(ERROR_FILE)).unwrap();
        assert!(err("b").contains("b has no contacts"), "{}", err("b"));
        assert!(err("c").contains("panicked") && err("c").contains("index out of bounds in c"));
        assert_eq!(s.samples[2].error.as_deref(), Some(err("c").trim()));
        for n in ["a", "d"] {
            assert!(out.join(n).join(DONE_FILE).is_file());
            assert!(!out.join(n).join(ERROR_FILE).exists());
        }
        for n in ["b", "c"] {
            assert!(!out.join(n).join(DONE_FILE).exists());
        }
        assert_eq!(
            s.samples[3].figures.as_ref().unwrap().get("mpjpe_mm"),
            Some(3.5)
        );
        assert!(s.samples[3].figures.as_ref().unwrap().seconds.is_some());
        assert_eq!(
            reports,
            [
                ("a".to_string(), 1, 4, 0),
                ("b".to_string(), 2, 4, 1),
                ("c".to_string(), 3, 4, 2),
                ("d".to_string(), 4, 4, 2)
            ]
        );
        // The summary on disk is the returned one.
        let text = std::fs::read_to_string(out.join("summary.json")).unwrap();
        assert_eq!(serde_json::from_str::<Summary>(&text).unwrap(), s);
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn resume_skips_done_samples_and_reruns_failed_ones() {
        let (root, d) = dataset("resume", &["a", "b", "c"]);
        let out = root.join("out");
        let mut calls = Vec::new();
        d.run(
            &out,
            &RunOptions::default(),
            fitter(&mut calls, &["b"], &[]),
            &mut |_| {},
        )
        .unwrap();
        assert_eq!(calls, ["a", "b", "c"]);
        // An unrelated file of a done sample must survive the next runs.
        std::fs::write(out.join("a").join("keep.txt"), "x").unwrap();
        // Second run: b now succeeds; a and c are skipped with their old figures.
        let mut calls = Vec::new();
        let mut etas = Vec::new();
        let s = d
            .run(
                &out,
                &RunOptions::default(),
                fitter(&mut calls, &[], &[]),
                &mut |p| etas.push((p.skipped, p.eta_s)),
            )
            .unwrap();
        assert_eq!(calls, ["b"]);
        use Status::*;
        assert_eq!(statuses(&s), [("a", Skipped), ("b", Done), ("c", Skipped)]);
        assert_eq!(
            s.samples[0].figures.as_ref().unwrap().get("mpjpe_mm"),
            Some(0.5)
        );
        assert_eq!(
            s.samples[2].figures.as_ref().unwrap().get("mpjpe_mm"),
            Some(2.5)
        );
        assert!(
            !out.join("b").join(ERROR_FILE).exists(),
            "stale error.txt removed"
        );
        // Before b was fitted nothing is known; after it, nothing remains.
        assert_eq!(etas, [(1, None), (1, Some(0.0)), (2, Some(0.0))]);
        assert!(out.join("a").join("keep.txt").is_file());
        // A marker that does not parse is not done.
        std::fs::write(out.join("c").join(DONE_FILE), "{ truncated").unwrap();
        let mut calls = Vec::new();
        let s = d
            .run(
                &out,
                &RunOptions::default(),
                fitter(&mut calls, &[], &[]),
                &mut |_| {},
            )
            .unwrap();
        assert_eq!(calls, ["c"]);
        assert_eq!(statuses(&s), [("a", Skipped), ("b", Skipped), ("c", Done)]);
        // --rerun fits everything again.
        let mut calls = Vec::new();
        let s = d
            .run(
                &out,
                &RunOptions { rerun: true },
                fitter(&mut calls, &["a"], &[]),
                &mut |_| {},
            )
            .unwrap();
        assert_eq!(calls, ["a", "b", "c"]);
        assert_eq!(statuses(&s), [("a", Failed), ("b", Done), ("c", Done)]);
        // A failed rerun leaves no marker over its half-replaced output.
        assert!(!out.join("a").join(DONE_FILE).exists());
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn bad_figures_fail_the_sample_and_non_finite_ones_round_trip() {
        let (root, d) = dataset("figures", &["a", "b"]);
        let out = root.join("out");
        let s = d
            .run(
                &out,
                &RunOptions::default(),
                |e, _| {
                    Ok(if e.name == "a" {
                        Figures::new().with("status", 1.0)
                    } else {
                        let mut f = Figures::new()
                            .with("nan", f64::NAN)
                            .with("inf", f64::INFINITY)
                            .with("neg", f64::NEG_INFINITY);
                        f.seconds = Some(7.25);
                        f.best_init = Some("x 90°".into());
                        f
                    })
                },
                &mut |_| {},
            )
            .unwrap();
        assert_eq!(s.samples[0].status, Status::Failed);
        assert!(s.samples[0]
            .error
            .as_ref()
            .unwrap()
            .contains("`status` is reserved"));
        let f = read_done(&out.join("b")).expect("b is done");
        assert!(f.get("nan").unwrap().is_nan());
        assert_eq!(f.get("inf"), Some(f64::INFINITY));
        assert_eq!(f.get("neg"), Some(f64::NEG_INFINITY));
        assert_eq!(f.seconds, Some(7.25), "the closure's own seconds are kept");
        assert_eq!(f.best_init.as_deref(), Some("x 90°"));
        std::fs::remove_dir_all(&root).unwrap();
    }

    fn record(name: &str, index: usize, status: Status, figures: Option<Figures>) -> SampleRecord {
        SampleRecord {
            name: name.into(),
            index,
            kind: SampleKind::EcFit,
            status,
            error: None,
            figures,
        }
    }

    #[test]
    fn summary_csv_has_every_figure_column_and_quotes_per_rfc_4180() {
        let mut failed = record("b,\"quoted\"", 1, Status::Failed, None);
        failed.error = Some("line one\nsaid \"no\", twice".into());
        let mut f = Figures::new().with("z_last", 2.0).with("a_first", 0.1);
        f.seconds = Some(1.5);
        f.best_init = Some("y 180°".into());
        let s = Summary {
            shard: None,
            missing_shards: vec![],
            samples: vec![
                record("a", 0, Status::Done, Some(f)),
                failed,
                record(
                    "c",
                    2,
                    Status::Skipped,
                    Some(Figures::new().with("m_mid", -3.0)),
                ),
            ],
        };
        assert_eq!(s.figure_names(), ["a_first", "m_mid", "z_last"]);
        let csv = s.to_csv();
        let want = "name,status,seconds,best_init,a_first,m_mid,z_last,error\r\n\
                    a,done,1.5,y 180°,0.1,,2,\r\n\
                    \"b,\"\"quoted\"\"\",failed,,,,,,\"line one\nsaid \"\"no\"\", twice\"\r\n\
                    c,skipped,,,,-3,,\r\n";
        assert_eq!(csv, want);
        // The file written by a run is the same text.
        let (root, d) = dataset("csv", &["x"]);
        let out = root.join("out");
        let s = d
            .run(
                &out,
                &RunOptions::default(),
                |_, _| Ok(Figures::new()),
                &mut |_| {},
            )
            .unwrap();
        assert_eq!(
            std::fs::read_to_string(out.join("summary.csv")).unwrap(),
            s.to_csv()
        );
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn shard_runs_write_their_own_summaries_and_merge_restores_dataset_order() {
        let (root, d) = dataset("merge", &["a", "b", "c", "d", "e"]);
        let out = root.join("out");
        for i in [1, 0] {
            let shard = d.shard(i, 2).unwrap();
            let mut calls = Vec::new();
            shard
                .run(
                    &out,
                    &RunOptions::default(),
                    fitter(&mut calls, &["d"], &[]),
                    &mut |_| {},
                )
                .unwrap();
        }
        assert!(out.join("summary.0-of-2.json").is_file());
        assert!(out.join("summary.1-of-2.csv").is_file());
        assert!(
            !out.join("summary.json").exists(),
            "shards never write the whole summary"
        );
        let m = merge_summaries(&out).unwrap();
        use Status::*;
        assert_eq!(
            statuses(&m),
            [
                ("a", Done),
                ("b", Done),
                ("c", Done),
                ("d", Failed),
                ("e", Done)
            ]
        );
        assert!(m.missing_shards.is_empty());
        let text = std::fs::read_to_string(out.join("summary.json")).unwrap();
        assert_eq!(serde_json::from_str::<Summary>(&text).unwrap(), m);
        assert_eq!(
            std::fs::read_to_string(out.join("summary.csv")).unwrap(),
            m.to_csv()
        );
        // One shard missing: a partial merge that says so.
        std::fs::remove_file(out.join("summary.1-of-2.json")).unwrap();
        let m = merge_summaries(&out).unwrap();
        assert_eq!(m.missing_shards, [1]);
        assert_eq!(statuses(&m), [("a", Done), ("c", Done), ("e", Done)]);
        // A stale summary of another cut: an error naming both files.
        std::fs::copy(
            out.join("summary.0-of-2.json"),
            out.join("summary.2-of-3.json"),
        )
        .unwrap();
        let e = merge_summaries(&out).unwrap_err().to_string();
        assert!(
            e.contains("summary.0-of-2.json") && e.contains("summary.2-of-3.json"),
            "{e}"
        );
        // A file whose content is another shard's.
        std::fs::rename(
            out.join("summary.2-of-3.json"),
            out.join("summary.1-of-2.json"),
        )
        .unwrap();
        let e = merge_summaries(&out).unwrap_err().to_string();
        assert!(
            e.contains("summary.1-of-2.json") && e.contains("shard 0/2"),
            "{e}"
        );
        // Nothing to merge.
        let e = merge_summaries(root.join("data")).unwrap_err().to_string();
        assert!(e.contains("no shard summaries"), "{e}");
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn summary_file_names_are_recognised_strictly() {
        assert_eq!(
            shard_of_summary_file("summary.3-of-8.json"),
            Some(Shard { index: 3, count: 8 })
        );
        for bad in [
            "summary.json",
            "summary.8-of-8.json",
            "summary.3-of-8.csv",
            "summary.+3-of-8.json",
            "summary.3-of-.json",
            "xsummary.3-of-8.json",
        ] {
            assert_eq!(shard_of_summary_file(bad), None, "{bad}");
        }
    }

    #[test]
    fn format_eta_reads_like_a_person_writes_it() {
        assert_eq!(format_eta(0.0), "0 s");
        assert_eq!(format_eta(12.4), "12 s");
        assert_eq!(format_eta(59.4), "59 s");
        assert_eq!(format_eta(59.6), "1 min 00 s");
        assert_eq!(format_eta(200.0), "3 min 20 s");
        assert_eq!(format_eta(3599.0), "59 min 59 s");
        assert_eq!(format_eta(3600.0), "1 h 00 min");
        assert_eq!(format_eta(3725.0), "1 h 02 min");
        assert_eq!(format_eta((3 * 3600 + 59 * 60 + 45) as f64), "4 h 00 min");
        assert_eq!(format_eta(100.0 * 3600.0), "100 h 00 min");
        for bad in [f64::NAN, f64::INFINITY, -1.0] {
            assert_eq!(format_eta(bad), "?");
        }
    }
}
