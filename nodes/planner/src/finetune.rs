//! The pieces of a motion-planning fine-tuning example (facts 5.4): the prompt the
//! `openai` reasoner sends to its motion stage, with the ground truth in place of what an
//! LLM would have answered before it: the rule-based chain of thought (notable objects)
//! and the driving-plan label of the ground-truth future as the reasoning, and the
//! ground-truth future itself as the answer. `agent_driver_replay::export` makes JSONL
//! from them; its tests check the user message against the prompt the chain really sends.

use agent_driver_tools::textframe::{num, TextFrame};
use agent_driver_tools::{Frame, ToolParams};

use crate::ego::EgoState;
use crate::embedded::{cot_text, notable_objects, EmbeddedParams, SeenObject};
use crate::motion::{waypoints_text, Waypoints};
use crate::plan::DrivingPlan;
use crate::prompts::motion_prompt;

/// What the embedded tool stage gathers on a frame: the perception text of the prompt
/// and the objects the chain of thought reasons about.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Perceived {
    /// `*****Perception Results:*****` and the tool texts (empty when no tool answered).
    pub text: String,
    /// The detected objects with their predictions attached.
    pub objects: Vec<SeenObject>,
}

/// The embedded tool stage on `frame`, in-process: the rule-chosen detection query, the
/// predictions of what it found, the shoulder distances (the chain's own stage, which
/// [`crate::describe_keyframe`] runs too).
pub fn embedded_perception(
    ego: &EgoState,
    frame: &Frame,
    tools: &ToolParams,
    p: &EmbeddedParams,
) -> Perceived {
    let p = crate::chain::tools::local_embedded_perception(ego, frame, tools, p);
    Perceived {
        text: p.text,
        objects: p.objects,
    }
}

/// The ground-truth reasoning: the rule-based notable objects of `objects` and the
/// reference's plan label of `future`, in the form the motion prompt carries it
/// (`Thoughts: ...` then `Driving Plan: ...`).
pub fn ground_truth_reasoning(
    ego: &EgoState,
    objects: &[SeenObject],
    future: &Waypoints,
    tf: TextFrame,
    p: &EmbeddedParams,
) -> String {
    let notable = notable_objects(ego, objects, p);
    let plan = DrivingPlan::label_future(ego.last_step(), future);
    format!(
        "{}Driving Plan: {}\n",
        cot_text(&notable, tf),
        plan.reference_label()
    )
}

/// The retrieved experience as the memory stage writes it into the prompt.
pub fn experience_text(trajectory: &Waypoints, score: f64, tf: TextFrame) -> String {
    format!(
        "*****Past Driving Experience for Reference:*****\nMost similar driving experience from memory with confidence score: {}:\nThe planned trajectory in this experience for your reference:\n{}\n",
        num(score),
        waypoints_text(trajectory, tf)
    )
}

/// The user message of the motion stage: ego prompt, perception, memory (commonsense
/// and experience), the reasoning, then the motion request.
pub fn motion_user_message(
    ego_prompt: &str,
    perception: &str,
    memory: &str,
    reasoning: &str,
) -> String {
    format!(
        "{ego_prompt}{perception}{memory}*****Reasoning:*****\n{reasoning}\n{}",
        motion_prompt()
    )
}

/// The answer the motion request asks for: the six waypoints as a list, 2 decimals.
pub fn motion_answer(future: &Waypoints, tf: TextFrame) -> String {
    waypoints_text(future, tf)
}

#[cfg(test)]
mod tests {
    use super::*;
    use agent_driver_tools::frame::Vec2;

    fn ego(v: f64) -> EgoState {
        EgoState::straight_ahead(v)
    }

    use crate::chain::tests::frame_with_stopped_car as frame_with_car;

    #[test]
    fn the_perception_text_is_the_one_describe_keyframe_gives() {
        let (tools, p) = (ToolParams::default(), EmbeddedParams::default());
        for frame in [frame_with_car(12.0), Frame::default()] {
            let e = ego(4.0);
            let got = embedded_perception(&e, &frame, &tools, &p);
            let (_, scenario) = crate::describe_keyframe(&e, &frame, &tools, &p);
            assert_eq!(
                format!("{}{}", e.prompt(tools.text_frame), got.text),
                scenario
            );
        }
        let got = embedded_perception(&ego(4.0), &frame_with_car(12.0), &tools, &p);
        assert_eq!(got.objects.len(), 1);
        assert_eq!(got.objects[0].id, 7);
    }

    #[test]
    fn the_reasoning_names_the_car_ahead_and_the_label_of_the_future() {
        let (tools, p) = (ToolParams::default(), EmbeddedParams::default());
        let e = ego(4.0);
        let seen = embedded_perception(&e, &frame_with_car(12.0), &tools, &p);
        // 2 m per step: a constant speed, straight on
        let fut: Waypoints = std::array::from_fn(|i| Vec2::new(2.0 * (i + 1) as f64, 0.0));
        let r = ground_truth_reasoning(&e, &seen.objects, &fut, TextFrame::Paper, &p);
        assert!(
            r.starts_with("Thoughts:\n - Notable Objects: car (id 7)"),
            "{r}"
        );
        assert!(
            r.ends_with("Driving Plan: MOVE FORWARD WITH A CONSTANT SPEED\n"),
            "{r}"
        );
        let none = ground_truth_reasoning(&e, &[], &fut, TextFrame::Paper, &p);
        assert!(none.contains("Notable Objects: None"), "{none}");
        assert_eq!(
            motion_answer(&fut, TextFrame::Paper),
            "[(0.00,2.00), (0.00,4.00), (0.00,6.00), (0.00,8.00), (0.00,10.00), (0.00,12.00)]"
        );
        let user = motion_user_message("E\n", "P\n", "M\n", &r);
        assert!(user.starts_with("E\nP\nM\n*****Reasoning:*****\nThoughts:"));
        assert!(user.ends_with(motion_prompt()));
    }
}
