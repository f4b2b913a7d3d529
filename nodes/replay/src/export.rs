//! `agent_driver export`: motion-planning fine-tuning data from scenario bags, as OpenAI
//! chat JSONL (one `{"messages":[system, user, assistant]}` object per line; facts 5.4).
//!
//! Each keyframe with a ground-truth future becomes one example: the system and user
//! messages are what the `openai` reasoner sends to its motion stage (ego prompt, the
//! embedded tool stage's perception, the memory's commonsense rules and — with a store —
//! the nearest experience that is not this keyframe itself, then the reasoning and the
//! motion request); the reasoning is the ground truth's (rule-based notable objects and
//! the plan label of the ground-truth future) and the answer is the ground-truth future
//! as the waypoint list the motion request asks for. Keyframes are sampled with a
//! seeded hash of their scene token and stamp: the same arguments give the same bytes.

use std::io::Write;
use std::path::{Path, PathBuf};

use agent_driver_interfaces::agent_driver_msgs::srv::QueryMemoryRequest;
use agent_driver_memory::{Commonsense, ExperienceStore, Memory, OpenOptions, DEFAULT_HISTORY_DIM};
use agent_driver_planner::access::poll_ready;
use agent_driver_planner::chain::{experience_key, scenario_text};
use agent_driver_planner::embedded::EmbeddedParams;
use agent_driver_planner::finetune::{
    embedded_perception, experience_text, ground_truth_reasoning, motion_answer,
    motion_user_message,
};
use agent_driver_planner::motion::{Waypoints, WAYPOINTS};
use agent_driver_planner::prompts::system_prompt;
use agent_driver_tools::frame::Vec2;
use agent_driver_tools::textframe::TextFrame;
use agent_driver_tools::ToolParams;
use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};

use crate::{read_bag, ScenarioKeyframe, Skips};

/// Options of `agent_driver export`.
#[derive(Debug, Clone)]
#[cfg_attr(feature = "cli", derive(clap::Args))]
pub struct ExportArgs {
    /// Scenario bags (rosbag2 directories, .mcap or .db3 files, see docs/bags.md).
    #[cfg_attr(feature = "cli", arg(required = true, num_args = 1.., value_name = "BAG"))]
    pub bags: Vec<PathBuf>,
    /// The JSONL file to write (default: standard output).
    #[cfg_attr(feature = "cli", arg(long, value_name = "FILE"))]
    pub out: Option<PathBuf>,
    /// Keep each keyframe with this probability (0 < RATIO <= 1).
    #[cfg_attr(feature = "cli", arg(long, default_value_t = 1.0, value_parser = parse_ratio))]
    pub ratio: f64,
    /// Seed of the sampling (same seed, same subset).
    #[cfg_attr(feature = "cli", arg(long, default_value_t = 0))]
    pub seed: u64,
    /// Text-layer convention of the prompts: paper or rep103.
    #[cfg_attr(feature = "cli", arg(long, default_value = "paper", value_parser = parse_text_frame))]
    pub text_frame: TextFrame,
    /// The commonsense rule directory [default: the package's `params/commonsense`:
    /// `share/agent_driver` of the install, or the checkout; `agent_driver` fills it in].
    #[cfg_attr(feature = "cli", arg(long, value_name = "DIR"))]
    pub commonsense: Option<PathBuf>,
    /// An experience store (`agent_driver memory build`): the user message then carries
    /// the nearest experience, as the planner's would (never the keyframe's own record).
    #[cfg_attr(feature = "cli", arg(long, value_name = "STORE"))]
    pub memory: Option<PathBuf>,
}

impl ExportArgs {
    /// The commonsense rule directory: as given, else `params/commonsense` (relative to
    /// the working directory, for library callers that do not fill it in).
    pub fn commonsense_dir(&self) -> PathBuf {
        self.commonsense
            .clone()
            .unwrap_or_else(|| PathBuf::from("params/commonsense"))
    }
}

/// Checks a sampling ratio: finite, above 0, at most 1.
pub fn check_ratio(r: f64) -> Result<f64, String> {
    if r.is_finite() && r > 0.0 && r <= 1.0 {
        Ok(r)
    } else {
        Err(format!("the ratio must be in (0, 1], got {r}"))
    }
}

// the `--ratio` / `--text-frame` parsers of the command line (and the tests)
#[cfg_attr(not(feature = "cli"), allow(dead_code))]
fn parse_ratio(s: &str) -> Result<f64, String> {
    let r: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("the ratio must be a number in (0, 1], got {s:?}"))?;
    check_ratio(r)
}

// the `--ratio` / `--text-frame` parsers of the command line (and the tests)
#[cfg_attr(not(feature = "cli"), allow(dead_code))]
fn parse_text_frame(s: &str) -> Result<TextFrame, String> {
    TextFrame::parse(s).ok_or_else(|| format!("unknown text frame {s:?} (paper or rep103)"))
}

/// One chat message of an example.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ChatMessage {
    /// `system`, `user` or `assistant`.
    pub role: String,
    /// The text.
    pub content: String,
}

/// One fine-tuning example (one JSONL line).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ChatExample {
    /// System, user, assistant.
    pub messages: Vec<ChatMessage>,
}

impl ChatExample {
    fn new(system: String, user: String, assistant: String) -> ChatExample {
        let m = |role: &str, content| ChatMessage {
            role: role.into(),
            content,
        };
        ChatExample {
            messages: vec![
                m("system", system),
                m("user", user),
                m("assistant", assistant),
            ],
        }
    }
}

/// Why a keyframe made no example.
#[derive(Debug, thiserror::Error)]
pub enum ExampleError {
    /// The keyframe cannot be used (counted and skipped).
    #[error("{0}")]
    Skipped(&'static str),
    /// The memory refused the query (a configuration error: every keyframe would fail).
    #[error("the memory query failed: {0}")]
    Memory(String),
}

/// Makes examples from keyframes: the tool library, the embedded reasoner's parameters
/// and the memory the prompts come from.
pub struct Exporter {
    tools: ToolParams,
    embedded: EmbeddedParams,
    memory: Memory,
    // an empty store's directory lives as long as the memory
    _dir: Option<tempfile::TempDir>,
}

impl Exporter {
    /// Prompts in `text_frame`, the rules of `commonsense` and, when given, the
    /// experiences of `store` (otherwise none, as with an empty memory).
    pub fn open(text_frame: TextFrame, commonsense: &Path, store: Option<&Path>) -> Result<Self> {
        let rules = Commonsense::load_dir(commonsense)
            .with_context(|| format!("loading commonsense rules from {}", commonsense.display()))?;
        let (path, dir) = match store {
            Some(p) => (p.to_path_buf(), None),
            None => {
                let dir = tempfile::tempdir().context("creating a temporary directory")?;
                (dir.path().join("empty.sqlite"), Some(dir))
            }
        };
        let store = ExperienceStore::open(
            &path,
            OpenOptions {
                create_if_missing: dir.is_some(),
                history_dim: DEFAULT_HISTORY_DIM,
            },
        )
        .with_context(|| format!("opening the experience store {}", path.display()))?;
        let mut e = Exporter::with_memory(text_frame, crate::ablate::offline_memory(rules, store)?);
        e._dir = dir;
        Ok(e)
    }

    /// With an open memory (no re-ranking is asked for).
    pub fn with_memory(text_frame: TextFrame, memory: Memory) -> Self {
        Exporter {
            tools: ToolParams {
                text_frame,
                ..ToolParams::default()
            },
            embedded: EmbeddedParams::default(),
            memory,
            _dir: None,
        }
    }

    /// The memory the prompts' commonsense and experiences come from.
    pub fn memory(&self) -> &Memory {
        &self.memory
    }

    /// The text frame of the prompts.
    pub fn text_frame(&self) -> TextFrame {
        self.tools.text_frame
    }

    /// The example of one keyframe.
    pub fn example(&self, k: &ScenarioKeyframe) -> Result<ChatExample, ExampleError> {
        if let Some(why) = k.future_problem {
            return Err(ExampleError::Skipped(why));
        }
        let future = k
            .future
            .ok_or(ExampleError::Skipped("no ground-truth future"))?;
        let tf = self.tools.text_frame;
        let ego_prompt = k.ego.prompt(tf);
        let seen = embedded_perception(&k.ego, &k.frame, &self.tools, &self.embedded);
        let context = scenario_text(&ego_prompt, &seen.text);
        let memory = self.memory_text(k, context)?;
        let reasoning = ground_truth_reasoning(&k.ego, &seen.objects, &future, tf, &self.embedded);
        Ok(ChatExample::new(
            system_prompt(tf),
            motion_user_message(&ego_prompt, &seen.text, &memory, &reasoning),
            motion_answer(&future, tf),
        ))
    }

    /// The memory's text as the chain's memory stage puts it into the prompt, with the
    /// nearest experience that is not the keyframe's own record (which would give the
    /// answer away when exporting the bag the store was built from).
    fn memory_text(&self, k: &ScenarioKeyframe, context: String) -> Result<String, ExampleError> {
        let key = experience_key(&k.ego);
        let req = QueryMemoryRequest {
            stamp: k.stamp.clone(),
            context,
            ego_state: key.ego,
            mission_goal: key.goal,
            history: key.history,
            top_k: 0,
            rerank: false,
            commonsense_sets: Vec::new(),
        };
        let resp = poll_ready(self.memory.query(&req));
        if !resp.ok {
            return Err(ExampleError::Memory(resp.error));
        }
        let mut text = resp.commonsense.clone();
        let own = |e: &agent_driver_interfaces::agent_driver_msgs::msg::Experience| {
            e.source_stamp == k.stamp && e.description == req.context
        };
        if let Some(e) = resp.candidates.iter().find(|e| !own(e)) {
            if e.trajectory.len() == WAYPOINTS {
                let w: Waypoints =
                    std::array::from_fn(|i| Vec2::new(e.trajectory[i].x, e.trajectory[i].y));
                if w.iter().all(|p| p.is_finite()) {
                    text.push_str(&experience_text(&w, e.score, self.tools.text_frame));
                }
            }
        }
        Ok(text)
    }
}

fn splitmix64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

/// Whether the sample of `seed` keeps keyframe `k` at `ratio`: a uniform draw from a
/// hash of the seed, the scene token and the stamp (so a keyframe's fate does not depend
/// on which other bags are exported with it).
pub fn sampled(seed: u64, k: &ScenarioKeyframe, ratio: f64) -> bool {
    if ratio >= 1.0 {
        return true;
    }
    // FNV-1a of the token: stable across runs and platforms, unlike std's hasher
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in k.scene_token.bytes() {
        h = (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3);
    }
    let x = splitmix64(seed ^ splitmix64(h ^ k.stamp_ns as u64));
    ((x >> 11) as f64 / (1u64 << 53) as f64) < ratio
}

/// What an export did.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ExportSummary {
    /// Keyframes read (with odometry).
    pub keyframes: usize,
    /// Examples written.
    pub written: usize,
    /// Keyframes the sample left out.
    pub not_sampled: usize,
    /// Keyframes that could not be used, by reason (the bag reader's and the export's).
    pub skips: Skips,
    /// The bags' damage reports.
    pub damage: Vec<String>,
}

impl std::fmt::Display for ExportSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} examples from {} keyframes; {} not sampled",
            self.written, self.keyframes, self.not_sampled
        )?;
        for (why, n) in &self.skips {
            write!(f, "; {n} skipped: {why}")?;
        }
        Ok(())
    }
}

/// Writes the examples of `bags` (in bag and keyframe order) as JSONL to `out`.
pub fn export_jsonl(
    bags: &[PathBuf],
    exporter: &Exporter,
    ratio: f64,
    seed: u64,
    out: &mut dyn Write,
) -> Result<ExportSummary> {
    let ratio = check_ratio(ratio).map_err(anyhow::Error::msg)?;
    let mut s = ExportSummary::default();
    for bag in bags {
        let k = read_bag(bag)?;
        s.damage
            .extend(k.damage.iter().map(|d| format!("{}: {d}", bag.display())));
        for (why, n) in &k.skips {
            *s.skips.entry(why).or_default() += n;
        }
        s.keyframes += k.frames.len();
        for f in &k.frames {
            if f.future.is_none() {
                let why = f.future_problem.unwrap_or("no ground-truth future");
                *s.skips.entry(why).or_default() += 1;
                continue;
            }
            if !sampled(seed, f, ratio) {
                s.not_sampled += 1;
                continue;
            }
            match exporter.example(f) {
                Ok(e) => {
                    let mut line = serde_json::to_string(&e)?;
                    line.push('\n');
                    out.write_all(line.as_bytes())
                        .context("writing the examples")?;
                    s.written += 1;
                }
                Err(ExampleError::Skipped(why)) => *s.skips.entry(why).or_default() += 1,
                Err(e) => bail!("{}: {e}", bag.display()),
            }
        }
    }
    Ok(s)
}

/// Runs the command: writes the file (or standard output) and prints the summary to
/// standard error.
pub fn run(args: &ExportArgs) -> Result<ExportSummary> {
    check_ratio(args.ratio).map_err(anyhow::Error::msg)?;
    let exporter = Exporter::open(
        args.text_frame,
        &args.commonsense_dir(),
        args.memory.as_deref(),
    )?;
    // into memory first, so a failed export leaves no half-written file
    let mut buf = Vec::new();
    let s = export_jsonl(&args.bags, &exporter, args.ratio, args.seed, &mut buf)?;
    for d in &s.damage {
        eprintln!("export: warning: {d} (what could be read is used)");
    }
    match &args.out {
        Some(path) => {
            if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("creating {}", dir.display()))?;
            }
            std::fs::write(path, &buf).with_context(|| format!("writing {}", path.display()))?;
        }
        None => {
            let mut stdout = std::io::stdout().lock();
            stdout
                .write_all(&buf)
                .and_then(|()| stdout.flush())
                .context("writing to standard output")?;
        }
    }
    eprintln!(
        "export: {s} (ratio {}, seed {}){}",
        args.ratio,
        args.seed,
        args.out
            .as_ref()
            .map(|p| format!(", written to {}", p.display()))
            .unwrap_or_default()
    );
    if s.written == 0 {
        eprintln!("export: warning: no example was written");
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ratios_outside_zero_to_one_are_refused_with_the_reason() {
        for bad in ["0", "-0.1", "1.5", "nan", "inf", "half"] {
            let e = parse_ratio(bad).unwrap_err();
            assert!(e.contains("the ratio must be"), "{bad}: {e}");
        }
        assert_eq!(parse_ratio("0.25"), Ok(0.25));
        assert_eq!(parse_ratio("1"), Ok(1.0));
        assert!(parse_text_frame("rep103").is_ok());
        assert!(parse_text_frame("enu")
            .unwrap_err()
            .contains("paper or rep103"));
    }
}
