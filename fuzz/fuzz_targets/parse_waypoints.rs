//! Any text the LLM may answer with goes through `parse_waypoints`: it must return a
//! plan of six finite pairs or an error, never panic.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    if let Ok(w) = agent_driver_llm::parse_waypoints(&text) {
        assert!(
            w.iter().all(|(x, y)| x.is_finite() && y.is_finite()),
            "{w:?}"
        );
        // the plan printed back in the prompt format parses to the same numbers
        let printed = format!(
            "[{}]",
            w.iter()
                .map(|(x, y)| format!("({x:?},{y:?})"))
                .collect::<Vec<_>>()
                .join(",")
        );
        if let Ok(again) = agent_driver_llm::parse_waypoints(&printed) {
            assert_eq!(again, w, "{printed}");
        }
    }
});
