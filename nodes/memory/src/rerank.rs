//! Stage two of experience retrieval: the LLM picks one of the K stage-one candidates.
//!
//! Unlike the reference (`int(reply) - 1` checked with `< K - 1`, so the last candidate
//! could never be chosen, and a prompt mixing 0- and 1-based numbers), candidates are
//! numbered 1..=K everywhere and any of them can be chosen. Any failure — unreachable
//! server, timeout, an answer that is not exactly one number in range — gives a
//! [`RerankOutcome::Fallback`] with the reason, and the caller keeps the stage-one best.

#[cfg(feature = "llm")]
use std::time::Duration;

#[cfg(feature = "llm")]
use agent_driver_llm::{ChatRequest, LlmClient, Message};

/// Marker in the system message, so logs, traces and test scripts can tell this stage's
/// requests apart.
pub const RERANK_MARKER: &str = "[stage:memory_rerank]";

/// What the LLM is shown of one candidate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RerankItem<'a> {
    /// The past scenario's text.
    pub description: &'a str,
    /// Its plan label.
    pub driving_plan: &'a str,
    /// Its stage-one score, exp(−distance).
    pub score: f64,
}

/// Why an answer could not be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ChoiceError {
    /// No number at all.
    #[error("no candidate number in the answer {0:?}")]
    NoNumber(String),
    /// Several different numbers.
    #[error("ambiguous answer {0:?}: more than one number")]
    Ambiguous(String),
    /// A number outside 1..=K.
    #[error("answer {got} is out of range 1..={k}")]
    OutOfRange {
        /// The number given (negative numbers as such).
        got: i64,
        /// Candidates offered.
        k: usize,
    },
}

/// Result of stage two.
#[derive(Debug, Clone, PartialEq)]
pub enum RerankOutcome {
    /// The LLM chose candidate `index` (0-based).
    Chosen {
        /// 0-based index into the candidates.
        index: usize,
    },
    /// The stage-one best stays chosen, for this reason.
    Fallback {
        /// What went wrong, for the response's `error` and the log.
        reason: String,
    },
}

/// Reads the chosen candidate from the reply: the reply must contain exactly one
/// distinct integer, 1-based, within 1..=`k`. Returns the 0-based index.
///
/// ```
/// use agent_driver_memory::rerank::parse_choice;
/// assert_eq!(parse_choice("3", 3), Ok(2));
/// assert_eq!(parse_choice("Past Driving Experience 2.", 3), Ok(1));
/// assert!(parse_choice("4", 3).is_err());
/// ```
pub fn parse_choice(reply: &str, k: usize) -> Result<usize, ChoiceError> {
    let excerpt = || reply.chars().take(80).collect::<String>();
    let bytes = reply.as_bytes();
    let mut numbers: Vec<i64> = Vec::new();
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i].is_ascii_digit() {
            let start = i;
            while i < bytes.len() && bytes[i].is_ascii_digit() {
                i += 1;
            }
            let negative = start > 0 && bytes[start - 1] == b'-';
            // Longer than i64 can hold: certainly out of range.
            let n = reply[start..i].parse::<i64>().unwrap_or(i64::MAX);
            let n = if negative { -n } else { n };
            if !numbers.contains(&n) {
                numbers.push(n);
            }
        } else {
            i += 1;
        }
    }
    match numbers.as_slice() {
        [] => Err(ChoiceError::NoNumber(excerpt())),
        [n] if *n >= 1 && (*n as u64) <= k as u64 => Ok((*n - 1) as usize),
        [n] => Err(ChoiceError::OutOfRange { got: *n, k }),
        _ => Err(ChoiceError::Ambiguous(excerpt())),
    }
}

/// The conversation asking the LLM to choose among `items` for `scenario`.
#[cfg(feature = "llm")]
pub fn rerank_messages(scenario: &str, items: &[RerankItem<'_>]) -> Vec<Message> {
    let k = items.len();
    let system = format!(
        "{RERANK_MARKER} You compare driving scenarios. You are given the current scenario \
         and {k} past driving experiences numbered 1 to {k}. Choose the one past experience \
         most similar to the current scenario, whose driven trajectory is the best reference \
         for planning now. Answer with its number only (1 to {k}), nothing else."
    );
    let mut user = format!(
        "Current scenario:\n{}\n\nFound {k} past driving experiences:\n",
        scenario.trim()
    );
    for (i, item) in items.iter().enumerate() {
        user.push_str(&format!(
            "\nPast driving experience {} (similarity {:.2}, driving plan: {}):\n{}\n",
            i + 1,
            item.score,
            item.driving_plan,
            item.description.trim()
        ));
    }
    user.push_str(&format!(
        "\nWhich past driving experience (1 to {k}) is most similar to the current scenario? \
         Answer with the number only."
    ));
    vec![Message::system(system), Message::user(user)]
}

/// Asks `client` to choose among `items`; never fails, falls back with a reason instead.
/// With fewer than two items there is nothing to choose and no request is made.
#[cfg(feature = "llm")]
pub async fn rerank(
    client: &LlmClient,
    scenario: &str,
    items: &[RerankItem<'_>],
    deadline: Duration,
) -> RerankOutcome {
    if items.len() < 2 {
        return RerankOutcome::Chosen { index: 0 };
    }
    if scenario.trim().is_empty() {
        return RerankOutcome::Fallback {
            reason: "the query has no scenario text to compare".into(),
        };
    }
    let mut req = ChatRequest::new(rerank_messages(scenario, items));
    req.temperature = Some(0.0);
    req.max_tokens = Some(16);
    req.deadline = Some(deadline);
    let reply = match client.chat(&req).await {
        Ok(r) => r,
        Err(e) => {
            return RerankOutcome::Fallback {
                reason: format!("LLM re-ranking failed ({}): {e}", e.kind()),
            }
        }
    };
    let text = match reply.text() {
        Ok(t) => t,
        Err(e) => {
            return RerankOutcome::Fallback {
                reason: format!("LLM re-ranking answer unusable: {e}"),
            }
        }
    };
    match parse_choice(text, items.len()) {
        Ok(index) => RerankOutcome::Chosen { index },
        Err(e) => RerankOutcome::Fallback {
            reason: format!("LLM re-ranking answer unusable: {e}"),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_candidate_including_the_last_can_be_chosen() {
        for k in 1..=5 {
            for n in 1..=k {
                assert_eq!(parse_choice(&n.to_string(), k), Ok(n - 1));
            }
        }
    }

    #[test]
    fn answers_with_words_around_one_number_are_accepted() {
        assert_eq!(parse_choice(" 2\n", 3), Ok(1));
        assert_eq!(parse_choice("**3**", 3), Ok(2));
        assert_eq!(
            parse_choice("Experience 1 is closest; experience 1.", 3),
            Ok(0)
        );
    }

    #[test]
    fn bad_answers_say_why() {
        assert_eq!(
            parse_choice("0", 3),
            Err(ChoiceError::OutOfRange { got: 0, k: 3 })
        );
        assert_eq!(
            parse_choice("4", 3),
            Err(ChoiceError::OutOfRange { got: 4, k: 3 })
        );
        assert_eq!(
            parse_choice("-1", 3),
            Err(ChoiceError::OutOfRange { got: -1, k: 3 })
        );
        assert_eq!(
            parse_choice("99999999999999999999999", 3),
            Err(ChoiceError::OutOfRange {
                got: i64::MAX,
                k: 3
            })
        );
        assert!(matches!(
            parse_choice("1 or 2", 3),
            Err(ChoiceError::Ambiguous(_))
        ));
        assert!(matches!(
            parse_choice("2.5", 3),
            Err(ChoiceError::Ambiguous(_))
        ));
        assert!(matches!(
            parse_choice("the second", 3),
            Err(ChoiceError::NoNumber(_))
        ));
        assert!(matches!(parse_choice("", 3), Err(ChoiceError::NoNumber(_))));
    }

    #[test]
    fn prompt_numbers_candidates_from_one_to_k() {
        let items = [
            RerankItem {
                description: "a",
                driving_plan: "STOP",
                score: 0.9,
            },
            RerankItem {
                description: "b",
                driving_plan: "MOVE FORWARD",
                score: 0.5,
            },
            RerankItem {
                description: "c",
                driving_plan: "TURN LEFT",
                score: 0.123,
            },
        ];
        let msgs = rerank_messages("now", &items);
        let user = format!("{:?}", msgs[1]);
        for needle in [
            "Past driving experience 1 (similarity 0.90, driving plan: STOP)",
            "Past driving experience 3 (similarity 0.12, driving plan: TURN LEFT)",
            "(1 to 3)",
        ] {
            assert!(user.contains(needle), "{needle} not in {user}");
        }
        assert!(!user.contains("experience 0"));
        assert!(format!("{:?}", msgs[0]).contains(RERANK_MARKER));
    }
}
