//! The fine-tuning export on the repository's sample bags: one example per keyframe with
//! a ground-truth future, in the OpenAI chat format, whose answer parses back to that
//! future; seeded sampling; the user message is byte for byte the prompt the `openai`
//! reasoner sends to its motion stage (checked over real HTTP against the scripted
//! server); and the store never hands a keyframe its own record.

use std::path::{Path, PathBuf};

use agent_driver_llm::{parse_waypoints, LlmClient, LlmConfig, ServerFlavor};
use agent_driver_planner::access::{LocalMemory, LocalTools};
use agent_driver_planner::chain::{plan_frame, ChainConfig, FrameInputs, Services};
use agent_driver_planner::openai::{OpenAiReasoner, OpenAiSettings};
use agent_driver_replay::ablate::setup;
use agent_driver_replay::export::{export_jsonl, ChatExample, Exporter};
use agent_driver_replay::{read_bag, ScenarioKeyframe};
use agent_driver_scripted_llm::{Match, Reply, Rule, Script, ScriptedServer};
use agent_driver_tools::textframe::TextFrame;
use agent_driver_tools::{ToolParams, ToolRegistry};
use serde_json::Value;

fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(p)
}

fn exporter(tf: TextFrame) -> Exporter {
    Exporter::open(tf, &repo("params/commonsense"), None).unwrap()
}

fn export(e: &Exporter, ratio: f64, seed: u64) -> (String, usize) {
    let mut out = Vec::new();
    let s = export_jsonl(&[repo("bags/val")], e, ratio, seed, &mut out).unwrap();
    (String::from_utf8(out).unwrap(), s.written)
}

fn with_future(frames: &[ScenarioKeyframe]) -> Vec<&ScenarioKeyframe> {
    frames.iter().filter(|k| k.future.is_some()).collect()
}

/// Checks one line's chat format and returns its messages' contents.
fn contents(line: &str) -> [String; 3] {
    let v: Value = serde_json::from_str(line).unwrap();
    let obj = v.as_object().unwrap();
    assert_eq!(obj.len(), 1, "only `messages`: {line}");
    let m = v["messages"].as_array().unwrap();
    assert_eq!(m.len(), 3);
    let roles: Vec<&str> = m.iter().map(|m| m["role"].as_str().unwrap()).collect();
    assert_eq!(roles, ["system", "user", "assistant"]);
    std::array::from_fn(|i| m[i]["content"].as_str().unwrap().to_string())
}

#[test]
fn every_keyframe_with_a_future_becomes_one_example_whose_answer_is_that_future() {
    let frames = read_bag(&repo("bags/val")).unwrap().frames;
    let truth = with_future(&frames);
    assert!(truth.len() > 100, "{} keyframes with a future", truth.len());
    for tf in [TextFrame::Paper, TextFrame::Rep103] {
        let (text, written) = export(&exporter(tf), 1.0, 0);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), truth.len());
        assert_eq!(written, truth.len());
        let mut notable = 0;
        for (line, k) in lines.iter().zip(&truth) {
            let [system, user, answer] = contents(line);
            assert!(system.contains(tf.describe()), "{system}");
            assert!(user.starts_with("*****Ego States:*****"), "{user}");
            assert!(user.contains("*****Reasoning:*****\nThoughts:\n"), "{user}");
            assert!(user.contains("*****Traffic rules:*****\n"), "{user}");
            assert!(
                !user.contains("Past Driving Experience"),
                "no store, no experience"
            );
            notable += usize::from(!user.contains("Notable Objects: None"));
            let pairs = parse_waypoints(&answer).unwrap();
            for (p, f) in pairs.iter().zip(k.future.unwrap()) {
                let back = tf.from_text([p.0, p.1]);
                assert!(back.distance(f) < 0.0071, "{answer} vs {f:?}");
            }
            // the reasoning's plan is the label of this very future
            let plan = agent_driver_planner::DrivingPlan::label_future(
                k.ego.last_step(),
                &k.future.unwrap(),
            );
            assert!(
                user.contains(&format!("Driving Plan: {}\n", plan.reference_label())),
                "{user}"
            );
        }
        assert!(notable > 10, "only {notable} examples with notable objects");
    }
}

#[test]
fn sampling_is_seeded_and_deterministic() {
    let e = exporter(TextFrame::Paper);
    let (all, n) = export(&e, 1.0, 0);
    let (a1, na) = export(&e, 0.5, 1);
    let (a2, _) = export(&e, 0.5, 1);
    let (b, nb) = export(&e, 0.5, 2);
    assert_eq!(a1, a2, "same seed, same bytes");
    assert_ne!(a1, b, "another seed, another subset");
    for (sub, k) in [(&a1, na), (&b, nb)] {
        assert!(k * 10 > n * 3 && k * 10 < n * 7, "{k} of {n} at ratio 0.5");
        // a subset, in the same order
        let mut full = all.lines();
        for line in sub.lines() {
            assert!(full.any(|l| l == line), "not in the full export: {line}");
        }
    }
    let mut out = Vec::new();
    let err = export_jsonl(&[repo("bags/val")], &e, 1.5, 0, &mut out).unwrap_err();
    assert!(
        err.to_string().contains("the ratio must be in (0, 1]"),
        "{err}"
    );
    assert!(out.is_empty());
}

#[test]
fn a_store_of_the_same_bag_never_gives_a_keyframe_its_own_record() {
    let val = repo("bags/val");
    let s = setup(std::slice::from_ref(&val), &repo("params/commonsense")).unwrap();
    let memory = s.memory;
    let e = Exporter::with_memory(TextFrame::Paper, memory);
    let frames = read_bag(&val).unwrap().frames;
    let (text, _) = export(&e, 1.0, 0);
    let (mut own_answer, mut with_experience) = (0, 0);
    for line in text.lines() {
        let [_, user, answer] = contents(line);
        if let Some(at) = user.find("for your reference:\n") {
            with_experience += 1;
            let rest = &user[at + "for your reference:\n".len()..];
            own_answer += usize::from(rest.lines().next() == Some(answer.as_str()));
        }
    }
    assert_eq!(with_experience, text.lines().count());
    // the plain nearest neighbour is the keyframe itself for almost every keyframe,
    // so without the exclusion nearly every experience would be the answer
    let mut nearest_is_self = 0;
    for k in with_future(&frames) {
        let key = agent_driver_planner::experience_key(&k.ego);
        let hits = e
            .memory()
            .store()
            .search(&key, 1, &agent_driver_memory::SearchConfig::default())
            .unwrap();
        nearest_is_self += usize::from(hits[0].payload.source_stamp_ns == k.stamp_ns);
    }
    assert!(nearest_is_self * 10 > frames.len() * 9, "{nearest_is_self}");
    assert!(
        own_answer * 5 < with_experience,
        "{own_answer} of {with_experience}"
    );
}

/// The export's system and user messages against what the chain's `openai` reasoner
/// really sends to its motion stage, over HTTP: the scripted server fails the tool stage
/// (the chain then runs the embedded tool stage, as the export does) and answers the
/// reasoning with the ground-truth reasoning, so both prompts must be equal byte for byte.
#[tokio::test]
async fn the_user_message_is_the_prompt_the_openai_motion_stage_sends() {
    let s = setup(&[repo("bags/train")], &repo("params/commonsense")).unwrap();
    let registry = ToolRegistry::new(ToolParams::default());
    let e = Exporter::with_memory(TextFrame::Paper, s.memory);
    let frames = read_bag(&repo("bags/val")).unwrap().frames;
    let truth = with_future(&frames);
    let mut checked = 0;
    let mut notable = 0;
    // the first keyframe of every scene and some later ones
    for k in truth.iter().step_by(7) {
        let example: ChatExample = e.example(k).unwrap();
        let user = &example.messages[1].content;
        let at = user.find("*****Reasoning:*****\n").unwrap() + "*****Reasoning:*****\n".len();
        let end = user[at..].find("\n\n").unwrap() + at;
        let reasoning = &user[at..end];
        notable += usize::from(!reasoning.contains("Notable Objects: None"));
        let script = Script::new(vec![
            Rule::new("tools", Reply::http(500)).when(Match {
                has_tools: Some(true),
                ..Match::default()
            }),
            Rule::new("motion", Reply::text(&example.messages[2].content)).when(Match {
                last_user_contains: Some("Answer only with the list".into()),
                ..Match::default()
            }),
            Rule::new("reasoning", Reply::text(reasoning)).when(Match {
                last_user_contains: Some("Answer exactly in this form".into()),
                ..Match::default()
            }),
        ]);
        let server = ScriptedServer::start(script).await.unwrap();
        let client = LlmClient::new(LlmConfig {
            base_url: server.base_url(),
            model: "scripted".into(),
            flavor: ServerFlavor::Openai,
            max_retries: 0,
            ..LlmConfig::default()
        })
        .unwrap();
        let reasoner = OpenAiReasoner {
            client,
            settings: OpenAiSettings {
                constrained_motion: false,
                ..OpenAiSettings::default()
            },
        };
        let tools = LocalTools {
            registry: &registry,
            frame: &k.frame,
        };
        let memory = LocalMemory(e.memory());
        let services = Services {
            tools: &tools,
            tools_fallback: None,
            memory: &memory,
            memory_fallback: None,
        };
        let inputs = FrameInputs {
            stamp: &k.stamp,
            ego: &k.ego,
            frame: &k.frame,
            missing: &[],
        };
        let out = plan_frame(&inputs, &services, &reasoner, &ChainConfig::default()).await;
        let requests = server.requests();
        server.shutdown().await;
        let motion: Vec<_> = requests
            .iter()
            .filter(|r| r.rule.as_deref() == Some("motion"))
            .collect();
        assert_eq!(motion.len(), 1, "reason: {}", out.reason());
        let sent = motion[0].body["messages"].as_array().unwrap();
        assert_eq!(sent.len(), 2);
        assert_eq!(sent[0]["role"], "system");
        assert_eq!(sent[0]["content"], example.messages[0].content.as_str());
        assert_eq!(sent[1]["role"], "user");
        assert_eq!(
            sent[1]["content"],
            user.as_str(),
            "reason: {}",
            out.reason()
        );
        assert!(
            user.contains("Past Driving Experience"),
            "the train store has experiences"
        );
        checked += 1;
    }
    assert!(checked >= 20, "{checked}");
    assert!(notable > 0, "no checked keyframe had a notable object");
}
