//! LLM calls and prompt size per frame of the `openai` reasoner, counted by the scripted
//! OpenAI-compatible server (a TEST FIXTURE over real HTTP on 127.0.0.1 that answers
//! every stage validly), over every keyframe of `bags/val` with the in-process tool
//! library and memory. Three variants: the default protocol (every schema in one call),
//! the reference's question per module, and the tool library off (the whole perception
//! in the prompt, no tool use).
//!
//! Prompt size is given two ways: the tokens the planner counted (`usage`, which the
//! fixture estimates from the message texts, ~4 characters a token) and the bytes of the
//! request bodies the server received (messages plus tool schemas).
//!
//! `cargo bench -p agent_driver_replay --bench llm_calls`; the figures go in
//! docs/benchmarks.md.

use std::path::Path;

use agent_driver_llm::{LlmClient, LlmConfig};
use agent_driver_planner::chain::ChainConfig;
use agent_driver_planner::openai::{OpenAiReasoner, OpenAiSettings, ToolProtocol};
use agent_driver_replay::ablate::{plan_one_with, setup};
use agent_driver_replay::latency::Spread;
use agent_driver_replay::read_bag;
use agent_driver_scripted_llm::{Match, Reply, Rule, Script, ScriptedServer};
use serde_json::json;

fn stage(marker: &str) -> Match {
    Match {
        last_user_contains: Some(marker.into()),
        ..Match::default()
    }
}

/// Valid answers for every stage of both protocols.
fn script() -> Script {
    let shoulder = Reply::tool_call(Some("m1"), "get_current_shoulder", json!({}));
    Script::new(vec![
        Rule::new(
            "tools",
            Reply::tool_call(Some("c1"), "get_front_object_detections", json!({})),
        )
        .when(stage("Call the perception functions")),
        Rule::new("module?", Reply::text("YES")).when(stage("Answer YES or NO only")),
        Rule::new(
            "detection",
            Reply::tool_call(Some("d1"), "get_front_object_detections", json!({})),
        )
        .when(stage("Call the detection functions")),
        Rule::new(
            "prediction",
            Reply::tool_call(Some("p1"), "get_all_future_trajectories", json!({})),
        )
        .when(stage("Call the prediction functions")),
        Rule::new("occupancy", Reply::text("DONE")).when(stage("Call the occupancy functions")),
        Rule::new("map", shoulder).when(stage("Call the map functions")),
        Rule::new(
            "reasoning",
            Reply::text(
                "Thoughts:\n - Notable Objects: none\n   Potential Effects: none\nDriving Plan: MOVE FORWARD WITH A CONSTANT SPEED",
            ),
        )
        .when(stage("Driving Plan: <BEHAVIOUR>")),
        Rule::new(
            "motion",
            Reply::text("[(0.00,3.00),(0.00,6.00),(0.00,9.00),(0.00,12.00),(0.00,15.00),(0.00,18.00)]"),
        )
        .when(stage("Plan a safe 3-second trajectory")),
    ])
}

fn main() -> anyhow::Result<()> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let setup = setup(&[root.join("bags/train")], &root.join("params/commonsense"))?;
    let frames = read_bag(&root.join("bags/val"))?.frames;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let variants = [
        ("all at once (default)", ToolProtocol::AllAtOnce, true),
        ("per module (reference)", ToolProtocol::PerModule, true),
        ("tool library off", ToolProtocol::AllAtOnce, false),
    ];
    println!(
        "llm_calls: {} keyframes of bags/val, scripted server answering every stage validly",
        frames.len()
    );
    for (name, protocol, tools_on) in variants {
        let server = rt.block_on(ScriptedServer::start(script()))?;
        let client = LlmClient::new(LlmConfig {
            base_url: server.base_url(),
            model: "scripted".into(),
            max_retries: 0,
            ..LlmConfig::default()
        })?;
        let reasoner = OpenAiReasoner {
            client,
            settings: OpenAiSettings {
                protocol,
                ..OpenAiSettings::default()
            },
        };
        let mut cfg = ChainConfig::default();
        cfg.switches.tools = tools_on;
        let (mut calls, mut tokens, mut bytes) = (Vec::new(), Vec::new(), Vec::new());
        let mut seen = 0;
        for f in &frames {
            let out = plan_one_with(&rt, f, &setup, &cfg, &reasoner);
            let reqs = server.requests();
            let frame_bytes: usize = reqs[seen..].iter().map(|r| r.body.to_string().len()).sum();
            assert_eq!(reqs.len() - seen, out.trace.llm.calls as usize);
            seen = reqs.len();
            calls.push(f64::from(out.trace.llm.calls));
            tokens.push(f64::from(out.trace.llm.prompt_tokens));
            bytes.push(frame_bytes as f64);
        }
        let (c, t, b) = (Spread::of(&calls), Spread::of(&tokens), Spread::of(&bytes));
        println!(
            "  {name:<24} LLM calls/frame median {:.0} (p99 {:.0}, max {:.0}); prompt tokens/frame median {:.0} (p99 {:.0}); request bytes/frame median {:.0} (p99 {:.0})",
            c.median,
            c.p99,
            calls.iter().cloned().fold(0.0, f64::max),
            t.median,
            t.p99,
            b.median,
            b.p99
        );
        rt.block_on(server.shutdown());
    }
    Ok(())
}
