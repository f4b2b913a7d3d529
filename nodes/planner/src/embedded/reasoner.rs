//! The embedded reasoner behind the chain's [`Reasoner`] trait: its rule-chosen tool
//! calls, and its own draft as the proposal.

use agent_driver_tools::textframe::TextFrame;
use agent_driver_tools::Frame;

use crate::access::BoxFuture;
use crate::chain::tools::embedded_tools;
use crate::chain::{
    Perception, PerceptionRequest, Proposal, ProposalRequest, Reasoner, Role, Stage, ToolCaller,
    Trace,
};

/// The rule-based reasoner: offline, deterministic, and every other reasoner's fallback.
#[derive(Clone, Copy, Debug, Default)]
pub struct EmbeddedReasoner;

impl Reasoner for EmbeddedReasoner {
    fn name(&self) -> &'static str {
        "embedded"
    }

    fn draft_role(&self) -> Role {
        Role::Assistant
    }

    fn perceive<'a, 'c: 'a>(
        &'a self,
        r: PerceptionRequest<'a>,
        caller: &'a mut ToolCaller<'c>,
        trace: &'a mut Trace,
    ) -> BoxFuture<'a, Perception> {
        Box::pin(embedded_tools(
            r.stamp,
            r.ego,
            r.cfg.text_frame,
            &r.cfg.embedded,
            caller,
            trace,
        ))
    }

    fn perceive_without_tools(&self, _: &Frame, _: TextFrame, trace: &mut Trace) -> Perception {
        trace.note(Stage::Tools, "tool use switched off");
        Perception::default()
    }

    fn propose<'a>(&'a self, r: ProposalRequest<'a>, _: &'a mut Trace) -> BoxFuture<'a, Proposal> {
        Box::pin(std::future::ready(*r.draft))
    }
}
