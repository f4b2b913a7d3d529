//! The evaluation report: one row per run (planner runs, then baselines), a Markdown
//! table per convention and a JSON document with the per-frame values.

use std::fmt::Write as _;

use serde::Serialize;

use crate::geometry::Convention;
use crate::metric::{aggregate, Metrics, RunResult};
use crate::EvalError;

/// A run with its aggregated metrics.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ScoredRun {
    /// Aggregated values.
    pub metrics: Metrics,
    /// The per-frame results they come from.
    #[serde(flatten)]
    pub run: RunResult,
}

/// Everything `eval` computed.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Report {
    /// The scenario bag scored against.
    pub scenario: String,
    /// Keyframes in it.
    pub frames: usize,
    /// Damage found in the scenario bag.
    pub damage: Vec<String>,
    /// One entry per table row.
    pub runs: Vec<ScoredRun>,
}

impl Report {
    /// Aggregates runs (e.g. merged from shards) into a report.
    pub fn from_runs(
        scenario: String,
        frames: usize,
        damage: Vec<String>,
        runs: Vec<RunResult>,
    ) -> Result<Self, EvalError> {
        let runs = runs
            .into_iter()
            .map(|run| {
                Ok(ScoredRun {
                    metrics: aggregate(&run.frames)?,
                    run,
                })
            })
            .collect::<Result<Vec<_>, EvalError>>()?;
        Ok(Report {
            scenario,
            frames,
            damage,
            runs,
        })
    }

    /// The Markdown tables, one per convention.
    pub fn table(&self) -> String {
        let mut out = String::new();
        for c in Convention::ALL {
            let what = match c {
                Convention::Stp3 => "mean over steps up to the horizon; vehicles + pedestrians",
                Convention::Uniad => "value at the horizon; vehicles only",
            };
            let _ = writeln!(
                out,
                "{} convention ({what}), {} frames\n",
                c.label(),
                self.frames
            );
            out.push_str(
                "| run | frames | missing | L2 1s (m) | L2 2s | L2 3s | L2 avg | Col 1s (%) | Col 2s | Col 3s | Col avg |\n",
            );
            out.push_str("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
            for r in &self.runs {
                let m = r.metrics.of(c);
                let _ = write!(
                    out,
                    "| {} | {} | {} |",
                    r.run.name,
                    r.metrics.frames,
                    r.metrics.missing + r.metrics.invalid
                );
                for v in m.l2 {
                    let _ = write!(out, " {v:.3} |");
                }
                for v in m.collision_percent {
                    let _ = write!(out, " {v:.2} |");
                }
                out.push('\n');
            }
            out.push('\n');
        }
        out
    }

    /// The report as pretty JSON.
    pub fn to_json(&self) -> Result<String, EvalError> {
        serde_json::to_string_pretty(self).map_err(|e| EvalError::Output(e.to_string()))
    }
}
