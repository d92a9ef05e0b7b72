//! `abs-hil sweep`: one controller over a grid of configuration values.
//! A value is set through the configuration's TOML form (any key of
//! `abs-hil config` works), then the configuration is read back and
//! validated, so a bad key or value is refused before anything runs.

use super::compare::{run_case_with, IdealMemo, Row};
use super::{progress, LeagueError};
use crate::config::Config;
use crate::matrix::Case;
use crate::plot::{self, HeatAxis};
use rayon::prelude::*;
use std::fmt::Write as _;
use std::path::Path;

/// One `--param KEY=LIST`.
#[derive(Debug, Clone, PartialEq)]
pub struct Param {
    /// Dotted key, e.g. `controller.abs.eta`.
    pub key: String,
    /// Its values, in order.
    pub values: Vec<toml::Value>,
}

/// A value as TOML reads it (`3`, `0.1`, `true`, `"x"`), else a bare string
/// (`smc`); floats must be finite.
fn parse_value(s: &str) -> Result<toml::Value, String> {
    let s = s.trim();
    if s.is_empty() {
        return Err("an empty value".into());
    }
    let parsed = toml::from_str::<toml::Table>(&format!("v = {s}")).ok().and_then(|mut t| t.remove("v"));
    let v = parsed.unwrap_or_else(|| toml::Value::String(s.into()));
    match v {
        toml::Value::Float(f) if !f.is_finite() => Err(format!("{s} is not a finite number")),
        v => Ok(v),
    }
}

/// A value as the CSV and the plots print it.
pub fn display(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        v => v.to_string(),
    }
}

impl Param {
    /// Parses `KEY=V1,V2,...`.
    pub fn parse(s: &str) -> Result<Self, String> {
        let (key, list) = s.split_once('=').ok_or_else(|| format!("'{s}' is not KEY=V1,V2,..."))?;
        let key = key.trim();
        if key.is_empty()
            || !key.split('.').all(|p| !p.is_empty() && p.chars().all(|c| c.is_alphanumeric() || c == '_'))
        {
            return Err(format!("'{key}' is not a dotted configuration key like controller.abs.eta"));
        }
        let values = list.split(',').map(parse_value).collect::<Result<Vec<_>, _>>()?;
        Ok(Self { key: key.into(), values })
    }
}

/// Sets the dotted `key` of a TOML document; an integer given for a float
/// key becomes a float. Tables on the way must exist.
pub fn set(root: &mut toml::Value, key: &str, value: toml::Value) -> Result<(), String> {
    let parts: Vec<&str> = key.split('.').collect();
    let (last, tables) = parts.split_last().ok_or("an empty key")?;
    let mut table = root.as_table_mut().ok_or("the configuration is not a table")?;
    for (i, p) in tables.iter().enumerate() {
        table = table.get_mut(*p).and_then(toml::Value::as_table_mut).ok_or_else(|| {
            format!("the configuration has no table [{}] (see `abs-hil config`)", tables[..=i].join("."))
        })?;
    }
    let value = match (table.get(*last), value) {
        (Some(toml::Value::Float(_)), toml::Value::Integer(i)) => toml::Value::Float(i as f64),
        (_, v) => v,
    };
    table.insert((*last).into(), value);
    Ok(())
}

/// One combination of the grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Point {
    /// The index of its value in each parameter.
    pub indices: Vec<usize>,
    /// The configuration.
    pub config: Config,
}

/// Every combination of the parameters' values (the first parameter
/// outermost), each a validated configuration on top of `base`.
pub fn grid(base: &Config, params: &[Param]) -> Result<Vec<Point>, LeagueError> {
    let root = toml::Value::try_from(base)
        .map_err(|e| LeagueError::Param { param: String::new(), message: format!("the base configuration: {e}") })?;
    let total: usize = params.iter().map(|p| p.values.len()).product();
    let mut points = Vec::with_capacity(total);
    for n in 0..total {
        let mut indices = vec![0; params.len()];
        let mut rest = n;
        for (i, p) in params.iter().enumerate().rev() {
            indices[i] = rest % p.values.len();
            rest /= p.values.len();
        }
        let mut doc = root.clone();
        let mut shown = Vec::new();
        for (p, &i) in params.iter().zip(&indices) {
            let v = &p.values[i];
            shown.push(format!("{}={}", p.key, display(v)));
            let bad = |message: String| LeagueError::Param { param: shown.join(" "), message };
            set(&mut doc, &p.key, v.clone()).map_err(bad)?;
        }
        let bad = |message: String| LeagueError::Param { param: shown.join(" "), message };
        let config: Config = doc.try_into().map_err(|e: toml::de::Error| bad(e.message().trim().to_string()))?;
        config.validate().map_err(|e| bad(e.message))?;
        points.push(Point { indices, config });
    }
    Ok(points)
}

/// The result of one combination over the cases.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepRow {
    /// The index of its value in each parameter.
    pub indices: Vec<usize>,
    /// Mean distance ratio over the cases.
    pub mean_ratio: f64,
    /// Worst distance ratio.
    pub worst_ratio: f64,
    /// The case of the worst ratio.
    pub worst_case: String,
    /// Cases with a lock longer than 0.1 s.
    pub lock_count: usize,
    /// Cases that did not stop in time.
    pub not_stopped: usize,
}

/// Runs every case on every point, in parallel with a progress bar.
pub fn run(grid: &[Point], cases: &[Case], seed: u64) -> Vec<SweepRow> {
    let jobs: Vec<(&Point, &Case)> = grid.iter().flat_map(|p| cases.iter().map(move |c| (p, c))).collect();
    let bar = progress(jobs.len(), "sweep");
    let memo = IdealMemo::default();
    let rows: Vec<Row> = jobs
        .par_iter()
        .map(|(point, case)| {
            // The point's configuration carries the controller (and any swept kind).
            let kind = point.config.controller.abs.kind;
            let (run, report) = run_case_with(&point.config, case, kind, seed, Some(&memo));
            bar.inc(1);
            Row::of(case, &run, &report)
        })
        .collect();
    bar.finish_and_clear();
    grid.iter()
        .zip(rows.chunks(cases.len().max(1)))
        .map(|(point, rows)| {
            let worst = rows.iter().max_by(|a, b| a.ratio.total_cmp(&b.ratio));
            SweepRow {
                indices: point.indices.clone(),
                mean_ratio: rows.iter().map(|r| r.ratio).sum::<f64>() / rows.len().max(1) as f64,
                worst_ratio: worst.map_or(f64::NAN, |r| r.ratio),
                worst_case: worst.map_or_else(String::new, |r| r.case.clone()),
                lock_count: rows.iter().filter(|r| r.lock_time_s > super::table::LOCK_COUNT_S).count(),
                not_stopped: rows.iter().filter(|r| !r.stopped).count(),
            }
        })
        .collect()
}

/// The CSV: the parameters' values, then the figures, one row per point.
pub fn csv(params: &[Param], rows: &[SweepRow]) -> String {
    let quote = |s: String| if s.contains([',', '"']) { format!("\"{}\"", s.replace('"', "\"\"")) } else { s };
    let mut o = String::new();
    for p in params {
        o += &p.key;
        o.push(',');
    }
    o += "mean_ratio,worst_ratio,worst_case,lock_count,not_stopped\n";
    for r in rows {
        for (p, &i) in params.iter().zip(&r.indices) {
            o += &quote(display(&p.values[i]));
            o.push(',');
        }
        let _ =
            writeln!(o, "{:.4},{:.4},{},{},{}", r.mean_ratio, r.worst_ratio, r.worst_case, r.lock_count, r.not_stopped);
    }
    o
}

/// The heat map of the mean ratio over the first two parameters (averaged
/// over any others); one row when there is one parameter.
pub fn heat_map(path: &Path, title: &str, params: &[Param], rows: &[SweepRow]) -> Result<(), LeagueError> {
    let axis = |p: Option<&Param>| match p {
        Some(p) => HeatAxis { label: p.key.clone(), ticks: p.values.iter().map(display).collect() },
        None => HeatAxis { label: String::new(), ticks: vec![String::new()] },
    };
    let (x, y) = (axis(params.first()), axis(params.get(1)));
    let mut sums = vec![vec![(0.0, 0_usize); x.ticks.len()]; y.ticks.len()];
    for r in rows {
        let (i, j) = (r.indices.first().copied().unwrap_or(0), r.indices.get(1).copied().unwrap_or(0));
        if let Some(cell) = sums.get_mut(j).and_then(|row| row.get_mut(i)) {
            *cell = (cell.0 + r.mean_ratio, cell.1 + 1);
        }
    }
    let values: Vec<Vec<Option<f64>>> =
        sums.iter().map(|row| row.iter().map(|&(s, n)| (n > 0).then(|| s / n as f64)).collect()).collect();
    Ok(plot::heat_map(path, title, &x, &y, &values)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn any_key_is_set_through_toml_and_validated() {
        let base = Config::default();
        let p = |s: &str| Param::parse(s).unwrap();
        let params = [p("controller.abs.eta=1,30"), p("controller.abs.kind=smc,none"), p("bus.sensor_latency_ms=2")];
        let grid = grid(&base, &params).unwrap();
        assert_eq!(grid.len(), 4);
        assert_eq!(grid[3].indices, vec![1, 1, 0]);
        let c = &grid[3].config;
        assert_eq!((c.controller.abs.eta, c.controller.abs.kind.name()), (30.0, "none"));
        assert_eq!(c.bus.sensor_latency_ms, Some(2.0), "an integer for a float, an absent optional key");
        assert!(matches!(grid_err(&base, "controller.abs.target_slip=1.5"), LeagueError::Param { .. }));
        assert!(
            matches!(grid_err(&base, "nothing.here=1"), LeagueError::Param { message, .. } if message.contains("[nothing]"))
        );
        assert!(Param::parse("controller.abs.eta").is_err() && Param::parse("a..b=1").is_err());
    }

    fn grid_err(base: &Config, s: &str) -> LeagueError {
        grid(base, &[Param::parse(s).unwrap()]).unwrap_err()
    }
}
