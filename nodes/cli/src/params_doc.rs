//! `agent_driver params-doc [--check]`: every node's parameter schema (from its config
//! struct, `agent_driver_params`) rewrites the marked tables of `docs/*.md`
//! (`<!-- params:NODE begin -->` ... `<!-- params:NODE end -->`) and is compared with
//! `params/NODE.yaml`. With `--check` nothing is written: a table or a file that differs
//! fails (the CI drift check in tests/run_all.sh).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use agent_driver_params::serde_json::{json, Value};
use agent_driver_params::{docgen, NodeParams, Schema};
use anyhow::{bail, Context as _};

/// Arguments of `params-doc`.
#[derive(clap::Args)]
pub struct ParamsDocArgs {
    /// Only compare: exit 1 when a docs table or a params file differs from the schema.
    #[arg(long)]
    check: bool,
    /// The checkout (with docs/ and params/).
    #[arg(long, default_value = ".")]
    root: PathBuf,
}

/// One node: its full schema, its params file, and the values that file sets on purpose
/// to something other than the default (each checked exactly).
pub struct NodeSchema {
    /// The schema.
    pub schema: Schema,
    /// `params/<node>.yaml`, relative to the checkout.
    pub yaml: &'static str,
    /// Deliberate non-default values of the file.
    pub overrides: Vec<(&'static str, Value)>,
}

fn of<T: NodeParams>(yaml: &'static str) -> NodeSchema {
    NodeSchema {
        schema: Schema::of::<T>().unwrap_or_else(|e| panic!("{}: {e}", T::NODE)),
        yaml,
        overrides: Vec::new(),
    }
}

/// Every node with a params file.
pub fn nodes() -> Vec<NodeSchema> {
    use agent_driver_detection_adapter::DetectionAdapterParams;
    use agent_driver_llm_params as llm_params;
    use agent_driver_map_adapter::MapAdapterParams;
    use agent_driver_memory::MemoryServiceParams;
    use agent_driver_occupancy_adapter::OccupancyAdapterParams;
    use agent_driver_planner::config::PlannerParams;
    use agent_driver_prediction_adapter::PredictionAdapterParams;
    use agent_driver_tool_server::ToolServerParams;

    let mut memory = of::<MemoryServiceParams>("params/memory_service.yaml");
    memory.schema = memory
        .schema
        .with(llm_params::schema("llm"))
        .expect("llm.* does not clash with memory_service's own names");
    // The launch's memory_service re-ranks with the local llama.cpp server (docs/memory.md).
    memory.overrides = vec![
        ("rerank.enabled", json!(true)),
        ("llm.model", json!("smollm2")),
        ("llm.request_timeout_s", json!(8.0)),
        ("llm.deadline_s", json!(10.0)),
        ("llm.max_retries", json!(1)),
    ];
    let mut planner = of::<PlannerParams>("params/planner.yaml");
    planner.schema = planner
        .schema
        .with(llm_params::schema("llm"))
        .expect("llm.* does not clash with the planner's own names");
    vec![
        planner,
        of::<DetectionAdapterParams>("params/detection_adapter.yaml"),
        of::<PredictionAdapterParams>("params/prediction_adapter.yaml"),
        of::<OccupancyAdapterParams>("params/occupancy_adapter.yaml"),
        of::<MapAdapterParams>("params/map_adapter.yaml"),
        of::<ToolServerParams>("params/tool_server.yaml"),
        memory,
    ]
}

/// The differences between `node`'s params file and its schema.
pub fn yaml_problems(root: &Path, node: &NodeSchema) -> anyhow::Result<Vec<String>> {
    let path = root.join(node.yaml);
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    Ok(match node.schema.check_yaml(&text, &node.overrides) {
        Ok(()) => Vec::new(),
        Err(problems) => problems
            .into_iter()
            .map(|p| format!("{}: {p}", node.yaml))
            .collect(),
    })
}

/// Runs `params-doc`.
pub fn run(args: &ParamsDocArgs) -> anyhow::Result<ExitCode> {
    let nodes = nodes();
    let tables: BTreeMap<String, String> = nodes
        .iter()
        .map(|n| (n.schema.node.clone(), n.schema.markdown_table()))
        .collect();
    let mut problems = Vec::new();
    for node in &nodes {
        problems.extend(yaml_problems(&args.root, node)?);
    }
    let docs = args.root.join("docs");
    let mut entries: Vec<PathBuf> = std::fs::read_dir(&docs)
        .with_context(|| format!("cannot list {}", docs.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "md"))
        .collect();
    entries.sort();
    let mut regions = 0;
    for path in entries {
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        if !text.contains("<!-- params:") {
            continue;
        }
        regions += tables
            .keys()
            .filter(|n| text.contains(&docgen::begin_marker(n)))
            .count();
        let new = docgen::rewrite(&text, &tables)
            .map_err(anyhow::Error::msg)
            .with_context(|| path.display().to_string())?;
        if new == text {
            continue;
        }
        if args.check {
            problems.push(format!(
                "{}: a parameter table differs from the schema (run `agent_driver params-doc`)",
                path.display()
            ));
        } else {
            std::fs::write(&path, new)
                .with_context(|| format!("cannot write {}", path.display()))?;
            println!("rewrote {}", path.display());
        }
    }
    for p in &problems {
        eprintln!("{p}");
    }
    if regions < tables.len() {
        let missing: Vec<&String> = tables
            .keys()
            .filter(|n| {
                !std::fs::read_dir(&docs)
                    .into_iter()
                    .flatten()
                    .flatten()
                    .any(|e| {
                        std::fs::read_to_string(e.path())
                            .is_ok_and(|t| t.contains(&docgen::begin_marker(n)))
                    })
            })
            .collect();
        if !missing.is_empty() {
            bail!(
                "no docs table for {missing:?} (add <!-- params:NODE begin/end --> to a docs/*.md)"
            );
        }
    }
    if problems.is_empty() {
        println!(
            "params-doc: {} nodes, docs tables and params files match their schemas",
            nodes.len()
        );
        Ok(ExitCode::SUCCESS)
    } else {
        Ok(ExitCode::from(1))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn root() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
    }

    fn check(node: &str) {
        let nodes = nodes();
        let n = nodes
            .iter()
            .find(|n| n.schema.node == node)
            .unwrap_or_else(|| panic!("no schema for {node}"));
        let problems = yaml_problems(&root(), n).unwrap();
        assert!(problems.is_empty(), "{problems:#?}");
        // the check can fail: a changed default, a typo and a wrong type are all found
        let text = std::fs::read_to_string(root().join(n.yaml)).unwrap();
        let p = n.schema.params.iter().find(|p| p.path.is_none()).unwrap();
        let leaf = p.name.rsplit('.').next().unwrap();
        let typo = text.replacen(&format!("{leaf}:"), &format!("{leaf}x:"), 1);
        assert_ne!(typo, text, "{node}: {leaf} not in the file");
        let e = n.schema.check_yaml(&typo, &n.overrides).unwrap_err();
        assert!(e.iter().any(|e| e.contains(&format!("{leaf}x"))), "{e:?}");
        assert!(
            e.iter()
                .any(|e| e.starts_with(&format!("{}: missing", p.name))),
            "{e:?}"
        );
    }

    #[test]
    fn planner_yaml_matches_its_schema() {
        check("planner");
    }

    #[test]
    fn detection_adapter_yaml_matches_its_schema() {
        check("detection_adapter");
    }

    #[test]
    fn prediction_adapter_yaml_matches_its_schema() {
        check("prediction_adapter");
    }

    #[test]
    fn occupancy_adapter_yaml_matches_its_schema() {
        check("occupancy_adapter");
    }

    #[test]
    fn map_adapter_yaml_matches_its_schema() {
        check("map_adapter");
    }

    #[test]
    fn tool_server_yaml_matches_its_schema() {
        check("tool_server");
    }

    #[test]
    fn memory_service_yaml_matches_its_schema() {
        check("memory_service");
    }

    #[test]
    fn a_changed_default_or_type_is_found() {
        let nodes = nodes();
        let ts = nodes
            .iter()
            .find(|n| n.schema.node == "tool_server")
            .unwrap();
        let text = std::fs::read_to_string(root().join(ts.yaml)).unwrap();
        let changed = text.replace("ring_size: 20 ", "ring_size: 21 ");
        assert_ne!(changed, text);
        let e = ts.schema.check_yaml(&changed, &[]).unwrap_err();
        assert_eq!(
            e,
            ["ring_size: the file gives 21, expected 20 (the default)"]
        );
        let typed = text.replace("leading_length: 10.0", "leading_length: 10");
        let e = ts.schema.check_yaml(&typed, &[]).unwrap_err();
        assert!(e[0].contains("type is double"), "{e:?}");
    }

    #[test]
    fn every_node_has_a_docs_table_in_sync() {
        let args = ParamsDocArgs {
            check: true,
            root: root(),
        };
        assert_eq!(run(&args).unwrap(), ExitCode::SUCCESS);
    }
}
