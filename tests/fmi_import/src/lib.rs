//! A second importer for the packaged FMU: the Rust `fmi` crate. The tests
//! in `tests/` drive the same scenarios as the fmpy tests and check that
//! both importers see the same trajectories, and that both match the
//! independent reference. This file holds what the tests share.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

pub const DIGITAL: &str = "DigitalHydrostaticTransmission";

/// The digital FMU: DHT_FMU, or the packaged one.
pub fn fmu_path() -> PathBuf {
    std::env::var_os("DHT_FMU")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join("fmu/DigitalHydrostaticTransmission.fmu"))
}

/// The FMU of a model of the crate; all are packaged beside the digital one.
pub fn fmu_path_of(model: &str) -> PathBuf {
    let digital = fmu_path();
    if model == DIGITAL {
        digital
    } else {
        digital.with_file_name(format!("{model}.fmu"))
    }
}

/// A CSV (or gzipped CSV) with a header line: column name -> values.
pub fn read_csv(path: &Path) -> Option<BTreeMap<String, Vec<f64>>> {
    let text = if path.exists() {
        std::fs::read_to_string(path).ok()?
    } else {
        use std::io::Read;
        let gz = std::fs::File::open(path.with_extension("csv.gz")).ok()?;
        let mut s = String::new();
        flate2::read::GzDecoder::new(gz)
            .read_to_string(&mut s)
            .ok()?;
        s
    };
    let mut lines = text.lines();
    let names: Vec<String> = lines
        .next()?
        .split(',')
        .map(|s| s.trim().to_owned())
        .collect();
    let mut cols: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    for l in lines.filter(|l| !l.trim().is_empty()) {
        for (c, v) in cols.iter_mut().zip(l.split(',')) {
            c.push(v.trim().parse().expect("a number"));
        }
    }
    Some(names.into_iter().zip(cols).collect())
}
