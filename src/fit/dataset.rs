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

use std::collections::BTreeMap;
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
/// Meant for job arrays: with SLURM, `#SBATCH --array=0-7` and
/// `--shard ${SLURM_ARRAY_TASK_ID}/${SLURM_ARRAY_TASK_COUNT}` (or `Shard::new(id, 8)` with
/// `id` read from `SLURM_ARRAY_TASK_ID`) give every task a disjoint part of the dataset, and
/// together the tasks cover every sample exactly once. The array must be numbered 0..count
/// with step 1. Each shard writes `summary.<i>-of-<n>.json/csv`, so shards sharing one output
/// directory do not clobber each other; [`merge_summaries`] joins them.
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
}
