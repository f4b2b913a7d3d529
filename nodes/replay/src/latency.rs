//! Per-stage latency summaries: of the `PlanResult`s a graph run recorded
//! (`agent_driver ablate --latency PLAN_BAG`), and of in-process runs (the bench).

use std::collections::BTreeMap;
use std::path::Path;

use agent_driver_bag::{BagReader, MessageFilter};
use agent_driver_interfaces::agent_driver_msgs::msg::PlanResult;
use serde::Serialize;

/// Median and 99th percentile of a sample (nearest rank).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Spread {
    /// Samples.
    pub n: usize,
    /// Median.
    pub median: f64,
    /// 99th percentile (nearest rank).
    pub p99: f64,
    /// Mean.
    pub mean: f64,
}

impl Spread {
    /// The spread of `v` (all zero when empty).
    pub fn of(v: &[f64]) -> Spread {
        if v.is_empty() {
            return Spread::default();
        }
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        let rank = |q: f64| s[((q * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1];
        Spread {
            n: s.len(),
            median: rank(0.5),
            p99: rank(0.99),
            mean: s.iter().sum::<f64>() / s.len() as f64,
        }
    }
}

/// What a plan bag says about the planner's timing.
#[derive(Clone, Debug, Default, Serialize)]
pub struct LatencySummary {
    /// PlanResults read.
    pub plans: usize,
    /// Per stage (seconds), in stage name order.
    pub stages: BTreeMap<String, Spread>,
    /// Sum of the stages per frame (seconds).
    pub frame: Spread,
    /// Keyframes per second between the first and the last PlanResult (log time).
    pub keyframes_per_s: f64,
    /// LLM calls per frame.
    pub llm_calls: Spread,
    /// Prompt tokens per frame.
    pub prompt_tokens: Spread,
}

/// Reads `topic`'s `PlanResult`s of a plan bag and summarises their latencies.
pub fn summarise_plan_bag(bag: &Path, topic: &str) -> anyhow::Result<LatencySummary> {
    let reader =
        BagReader::open(bag).map_err(|e| anyhow::anyhow!("opening {}: {e}", bag.display()))?;
    let mut stages: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let (mut frame, mut calls, mut tokens, mut times) = (vec![], vec![], vec![], vec![]);
    for m in reader.messages_filtered(&MessageFilter::new().topics([topic])) {
        let p: PlanResult = m
            .decode()
            .map_err(|e| anyhow::anyhow!("{}: a PlanResult did not decode: {e}", bag.display()))?;
        let mut total = 0.0;
        for l in &p.latencies {
            stages.entry(l.stage.clone()).or_default().push(l.seconds);
            total += l.seconds;
        }
        frame.push(total);
        calls.push(f64::from(p.llm_calls));
        tokens.push(f64::from(p.prompt_tokens));
        times.push(m.log_time);
    }
    if frame.is_empty() {
        anyhow::bail!("{}: no PlanResult on {topic}", bag.display());
    }
    let span = (times.iter().max().unwrap() - times.iter().min().unwrap()) as f64 * 1e-9;
    Ok(LatencySummary {
        plans: frame.len(),
        stages: stages
            .into_iter()
            .map(|(k, v)| (k, Spread::of(&v)))
            .collect(),
        frame: Spread::of(&frame),
        keyframes_per_s: if span > 0.0 {
            (frame.len() - 1) as f64 / span
        } else {
            0.0
        },
        llm_calls: Spread::of(&calls),
        prompt_tokens: Spread::of(&tokens),
    })
}

impl LatencySummary {
    /// A plain-text table (milliseconds).
    pub fn table(&self) -> String {
        let mut s = format!(
            "{} PlanResults, {:.2} keyframes/s (first to last)\n{:<18} {:>10} {:>10} {:>10}\n",
            self.plans, self.keyframes_per_s, "stage", "median ms", "p99 ms", "mean ms"
        );
        let row = |name: &str, v: &Spread| {
            format!(
                "{name:<18} {:>10.3} {:>10.3} {:>10.3}\n",
                v.median * 1e3,
                v.p99 * 1e3,
                v.mean * 1e3
            )
        };
        for (k, v) in &self.stages {
            s.push_str(&row(k, v));
        }
        s.push_str(&row("frame (sum)", &self.frame));
        s.push_str(&format!(
            "LLM calls/frame median {} p99 {}; prompt tokens/frame median {} p99 {}\n",
            self.llm_calls.median,
            self.llm_calls.p99,
            self.prompt_tokens.median,
            self.prompt_tokens.p99
        ));
        s
    }
}

#[cfg(test)]
mod tests {
    use super::Spread;

    #[test]
    fn nearest_rank_percentiles() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        let s = Spread::of(&v);
        assert_eq!((s.n, s.median, s.p99), (100, 50.0, 99.0));
        assert_eq!(Spread::of(&[3.0]).p99, 3.0);
        assert_eq!(Spread::of(&[]).n, 0);
    }
}
