//! The results folder of a run (docs/design.md section 5): `meta.toml`, `timeseries.csv`,
//! `coupling.csv`, `diagnosis.txt`. `crate::run` writes it, `crate::report` and
//! `crate::convergence` read it; neither needs the other.
//!
//! Crash safety (issue 14): a CSV row reaches the file in one `write(2)` of whole rows
//! ([`CsvFile`] buffers complete rows only), and the small files are written to a temporary file
//! and renamed over the target ([`write_atomic`]), so a kill at any instant leaves whole rows and
//! either the old or the new `meta.toml`/`report.md`, never half of one. Both writers hold
//! `crate::signals::write_guard` while writing, so a second Ctrl-C cannot cut a row either.
//! [`Table::read`] skips an unterminated last line (only a SIGKILL during a multi-page write
//! could leave one).

use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Run metadata written next to the CSV files.
#[derive(Debug, Clone, Serialize, Deserialize, Default)]
pub struct Meta {
    pub scene: String,
    pub description: Option<String>,
    pub fmus: Vec<String>,
    pub step: f64,
    pub tolerance: Option<f64>,
    pub start_time: f64,
    pub end_time: f64,
    pub cycle_length: Option<f64>,
    pub atrial_systole_start: f64,
    pub atrial_systole_window: Option<f64>,
    pub chambers: Vec<String>,
    pub heart: Option<String>,
    pub circulation: Option<String>,
    pub steps: usize,
    pub substeps: usize,
    pub mean_iterations: f64,
    pub max_residual_ml: f64,
    pub rollbacks: usize,
    pub fd_steps: usize,
    pub wall_s: f64,
    pub stopped: Option<String>,
    pub terminated: Option<String>,
    pub limit_cycle_at: Option<f64>,
    pub notes: Vec<String>,
    pub plots: bool,
    /// The chambers of the per-beat metrics and their columns (scene `report.chambers`, by
    /// default one per coupled pair).
    #[serde(default)]
    pub metrics: Vec<MetricChamber>,
    /// Chambers that also get the atrial-systole table (scene `report.atria`).
    #[serde(default)]
    pub atria: Vec<String>,
    /// Unit of each recorded column (from the model descriptions), for the plot axes.
    #[serde(default)]
    pub units: std::collections::BTreeMap<String, String>,
}

/// A chamber of the cardiac metrics: its name and the timeseries columns of its pressure (mmHg)
/// and volume (mL).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MetricChamber {
    pub name: String,
    pub pressure: String,
    pub volume: String,
}

impl Meta {
    /// The metric chambers; folders written before `metrics` existed: `p_<c>` and
    /// `<heart>.V_<c>` of each coupled chamber.
    pub fn metric_chambers(&self) -> Vec<MetricChamber> {
        if !self.metrics.is_empty() {
            return self.metrics.clone();
        }
        let heart = self.heart.as_deref().unwrap_or("heart");
        self.chambers
            .iter()
            .map(|c| MetricChamber {
                name: c.clone(),
                pressure: format!("p_{c}"),
                volume: format!("{heart}.V_{c}"),
            })
            .collect()
    }

    pub fn write(&self, path: &Path) -> Result<(), String> {
        let t = toml::to_string(self).map_err(|e| format!("meta: {e}"))?;
        write_atomic(path, t.as_bytes())
    }

    pub fn read(path: &Path) -> Result<Self, String> {
        let t = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        toml::from_str(&t).map_err(|e| format!("{}: {e}", path.display()))
    }
}

/// Write `bytes` to `path` through `path.tmp` + rename: readers see the old or the new file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), String> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    let err = |e: std::io::Error| format!("{}: {e}", path.display());
    // A second Ctrl-C waits for this write (crate::signals), so no `.tmp` is left behind.
    let _g = crate::signals::write_guard();
    {
        let mut f = std::fs::File::create(&tmp).map_err(err)?;
        f.write_all(bytes).map_err(err)?;
        f.sync_data().map_err(err)?;
    }
    std::fs::rename(&tmp, path).map_err(err)
}

/// A CSV file written row by row. Rows are collected in memory and handed to the kernel in one
/// `write_all` of whole rows (after every communication step), so a kill lands between rows; only
/// a SIGKILL in the middle of a write of more than a page could cut one, and [`Table::read`]
/// skips such a last line.
pub struct CsvFile {
    path: PathBuf,
    file: std::fs::File,
    buf: Vec<u8>,
    /// Bytes handed to the kernel so far (the file's length after a flush).
    written: u64,
}

impl CsvFile {
    /// Create (truncate) `path` and write the header line.
    pub fn create(path: &Path, header: &str) -> Result<Self, String> {
        let file = std::fs::File::create(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let mut f = CsvFile {
            path: path.to_path_buf(),
            file,
            buf: Vec::new(),
            written: 0,
        };
        f.line(header);
        f.flush()?;
        Ok(f)
    }

    /// Reopen a file of a resumed run: cut it to its first `len` bytes (the length at the
    /// checkpoint, `crate::checkpoint`) and append after them.
    pub fn reopen(path: &Path, len: u64) -> Result<Self, String> {
        let err = |e: std::io::Error| format!("{}: {e}", path.display());
        let file = std::fs::OpenOptions::new()
            .append(true)
            .open(path)
            .map_err(err)?;
        let have = file.metadata().map_err(err)?.len();
        if have < len {
            return Err(format!(
                "{}: {have} bytes, shorter than the {len} bytes at the checkpoint",
                path.display()
            ));
        }
        file.set_len(len).map_err(err)?;
        Ok(CsvFile {
            path: path.to_path_buf(),
            file,
            buf: Vec::new(),
            written: len,
        })
    }

    /// Bytes on disk after the last flush.
    pub fn written(&self) -> u64 {
        self.written
    }

    /// Queue one whole line (without the newline).
    pub fn line(&mut self, l: &str) {
        self.buf.extend_from_slice(l.as_bytes());
        self.buf.push(b'\n');
        // Bound the memory of a long run between flushes.
        if self.buf.len() > 1 << 20 {
            let _ = self.flush();
        }
    }

    /// Queue one row of numbers (Rust's shortest round-trip formatting).
    pub fn row(&mut self, vals: &[f64]) {
        let mut s = String::with_capacity(vals.len() * 20);
        for (i, v) in vals.iter().enumerate() {
            if i > 0 {
                s.push(',');
            }
            s += &v.to_string();
        }
        self.line(&s);
    }

    /// Hand the queued whole rows to the kernel.
    pub fn flush(&mut self) -> Result<(), String> {
        if self.buf.is_empty() {
            return Ok(());
        }
        let r = {
            let _g = crate::signals::write_guard();
            self.file.write_all(&self.buf)
        };
        if r.is_ok() {
            self.written += self.buf.len() as u64;
        }
        self.buf.clear();
        r.map_err(|e| format!("writing {}: {e}", self.path.display()))
    }
}

impl Drop for CsvFile {
    fn drop(&mut self) {
        let _ = self.flush();
    }
}

/// A numeric CSV table (header + columns).
#[derive(Debug, Clone)]
pub struct Table {
    pub header: Vec<String>,
    pub cols: Vec<Vec<f64>>,
}

impl Table {
    pub fn read(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let mut lines = text.lines();
        let header: Vec<String> = lines
            .next()
            .ok_or_else(|| format!("{}: empty", path.display()))?
            .split(',')
            .map(|s| s.trim().trim_matches('"').to_string())
            .collect();
        let mut cols = vec![Vec::new(); header.len()];
        // A last line without its newline was cut by a kill during the write: not a row.
        let lines: Vec<&str> = lines.collect();
        let whole = if text.ends_with('\n') {
            lines.len()
        } else {
            lines.len().saturating_sub(1)
        };
        for (ln, l) in lines.into_iter().take(whole).enumerate() {
            if l.trim().is_empty() {
                continue;
            }
            let f: Vec<&str> = l.split(',').collect();
            if f.len() != header.len() {
                return Err(format!(
                    "{}: line {}: {} fields, header has {}",
                    path.display(),
                    ln + 2,
                    f.len(),
                    header.len()
                ));
            }
            for (c, x) in cols.iter_mut().zip(f) {
                c.push(
                    x.trim()
                        .parse::<f64>()
                        .map_err(|e| format!("{}: line {}: {x:?}: {e}", path.display(), ln + 2))?,
                );
            }
        }
        Ok(Table { header, cols })
    }

    pub fn col(&self, name: &str) -> Option<&[f64]> {
        self.header
            .iter()
            .position(|h| h == name)
            .map(|i| self.cols[i].as_slice())
    }

    pub fn rows(&self) -> usize {
        self.cols.first().map_or(0, |c| c.len())
    }
}

/// A time sum of many steps (3.5999999999999996) printed as the user set it (3.6): rounded to
/// the nanosecond, far below any communication step.
pub fn tidy_time(t: f64) -> f64 {
    (t * 1e9).round() / 1e9
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rows queued, flushed and read back give the same numbers; the file always ends in '\n'.
    #[test]
    fn csv_rows_round_trip_and_end_whole() {
        let dir = std::env::temp_dir().join(format!("cosim-csv-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("t.csv");
        let mut f = CsvFile::create(&p, "a,b").unwrap();
        f.row(&[0.1, 1e-300]);
        f.flush().unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        assert!(text.ends_with('\n'));
        f.row(&[0.30000000000000004, -2.5]);
        drop(f);
        let t = Table::read(&p).unwrap();
        assert_eq!(t.col("a").unwrap(), &[0.1, 0.30000000000000004]);
        assert_eq!(t.col("b").unwrap(), &[1e-300, -2.5]);
        write_atomic(&dir.join("m.toml"), b"x = 1\n").unwrap();
        assert_eq!(
            std::fs::read_to_string(dir.join("m.toml")).unwrap(),
            "x = 1\n"
        );
        assert!(!dir.join("m.toml.tmp").exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
