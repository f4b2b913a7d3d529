//! Commonsense memory: named sets of text rules read from YAML files, chosen per query.
//!
//! A file holds rule sets under `sets:`:
//!
//! ```yaml
//! sets:
//!   rain:
//!     title: Driving in rain
//!     context_keywords: [rain, wet road]
//!     rules:
//!       - A wet road roughly doubles the braking distance.
//! ```
//!
//! The reference code has one fixed list and no selection; here the applicable sets come
//! from a parameter, from the query, and optionally from keywords in the scenario text.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Deserializer};

/// Loading or selection failures; parse errors name the file and the line.
#[derive(Debug, thiserror::Error)]
pub enum CommonsenseError {
    /// The directory or a file cannot be read.
    #[error("cannot read commonsense rules at {}: {source}", path.display())]
    Io {
        /// The path that failed.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A file is not valid YAML or does not have the rule-set shape.
    #[error("malformed commonsense file {}{}: {message}", path.display(), line.map(|l| format!(" (line {l})")).unwrap_or_default())]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line of the problem, when the parser knows it.
        line: Option<usize>,
        /// What is wrong.
        message: String,
    },
    /// Two files define a set with the same name.
    #[error("commonsense set `{name}` is defined in both {} and {}", first.display(), second.display())]
    Duplicate {
        /// The set name.
        name: String,
        /// The file that defined it first.
        first: PathBuf,
        /// The file that defined it again.
        second: PathBuf,
    },
    /// The directory holds no `*.yaml` file.
    #[error("no commonsense rule files (*.yaml) in {}", dir.display())]
    NoFiles {
        /// The directory.
        dir: PathBuf,
    },
    /// A requested or configured set does not exist.
    #[error("unknown commonsense set `{name}` (known: {known})")]
    UnknownSet {
        /// The name asked for.
        name: String,
        /// The names that exist, comma-separated.
        known: String,
    },
}

/// A set name: lower-case letters, digits and `_`, so names are easy to pass in `-p`.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
struct SetName(String);

impl<'de> Deserialize<'de> for SetName {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        let ok = !s.is_empty()
            && s.chars()
                .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_');
        if ok {
            Ok(SetName(s))
        } else {
            Err(serde::de::Error::custom(format!(
                "set name `{s}` must be non-empty and use only a-z, 0-9 and _"
            )))
        }
    }
}

/// One non-empty line of text (a rule or a keyword).
#[derive(Debug, Clone)]
struct Text(String);

impl<'de> Deserialize<'de> for Text {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        // Checked inside the visitor, so the YAML parser attaches this item's own line to
        // the error (checked afterwards, it would carry the enclosing list's line).
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = Text;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a one-line text")
            }
            fn visit_str<E: serde::de::Error>(self, s: &str) -> Result<Text, E> {
                let t = s.trim();
                if t.is_empty() {
                    return Err(E::custom("empty text is not allowed here"));
                }
                if t.contains('\n') {
                    return Err(E::custom(
                        "one rule or keyword per list item, without line breaks",
                    ));
                }
                Ok(Text(t.to_string()))
            }
        }
        d.deserialize_str(V)
    }
}

fn non_empty_rules<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<Text>, D::Error> {
    let rules = Vec::<Text>::deserialize(d)?;
    if rules.is_empty() {
        return Err(serde::de::Error::custom(
            "a rule set needs at least one rule",
        ));
    }
    Ok(rules)
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileDoc {
    sets: BTreeMap<SetName, SetDoc>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SetDoc {
    title: Text,
    #[serde(deserialize_with = "non_empty_rules")]
    rules: Vec<Text>,
    #[serde(default)]
    context_keywords: Vec<Text>,
}

/// One named set of rules.
#[derive(Debug, Clone, PartialEq)]
pub struct RuleSet {
    /// The set's name (`default`, `rain`, ...).
    pub name: String,
    /// Heading shown above the rules.
    pub title: String,
    /// The rules, one sentence each.
    pub rules: Vec<String>,
    /// Words or phrases that select this set when they occur in the query context.
    pub context_keywords: Vec<String>,
    /// The file it came from.
    pub source: PathBuf,
}

impl RuleSet {
    /// Whether one of the set's keywords occurs in `context` as whole words, any case.
    pub fn matches_context(&self, context: &str) -> bool {
        let context = context.to_lowercase();
        self.context_keywords
            .iter()
            .any(|k| contains_words(&context, &k.to_lowercase()))
    }
}

/// `needle` occurs in `haystack` with no letter or digit directly before or after it.
fn contains_words(haystack: &str, needle: &str) -> bool {
    let mut from = 0;
    while let Some(pos) = haystack[from..].find(needle) {
        let start = from + pos;
        let end = start + needle.len();
        let before = haystack[..start].chars().next_back();
        let after = haystack[end..].chars().next();
        let boundary = |c: Option<char>| c.is_none_or(|c| !c.is_alphanumeric());
        if boundary(before) && boundary(after) {
            return true;
        }
        from = start + needle.chars().next().map_or(1, char::len_utf8);
    }
    false
}

/// All rule sets known to a node, in file-name order, then set-name order.
#[derive(Debug, Clone, Default)]
pub struct Commonsense {
    sets: Vec<RuleSet>,
}

impl Commonsense {
    /// Reads every `*.yaml` file of `dir` (sorted by name, so the order is stable).
    ///
    /// ```
    /// # fn main() -> Result<(), Box<dyn std::error::Error>> {
    /// let dir = tempfile::tempdir()?;
    /// std::fs::write(dir.path().join("a.yaml"), "sets:\n  default:\n    title: Rules\n    rules: [Drive safely.]\n")?;
    /// let cs = agent_driver_memory::Commonsense::load_dir(dir.path())?;
    /// let sets = cs.select(&[], &["default".to_string()], None)?;
    /// assert_eq!(agent_driver_memory::Commonsense::render(&sets), "*****Rules:*****\n- Drive safely.\n");
    /// # Ok(()) }
    /// ```
    pub fn load_dir(dir: &Path) -> Result<Self, CommonsenseError> {
        let io = |source| CommonsenseError::Io {
            path: dir.to_path_buf(),
            source,
        };
        let mut files = Vec::new();
        for entry in std::fs::read_dir(dir).map_err(io)? {
            let path = entry.map_err(io)?.path();
            let is_yaml = path.extension().is_some_and(|e| e == "yaml" || e == "yml");
            if is_yaml && path.is_file() {
                files.push(path);
            }
        }
        files.sort();
        if files.is_empty() {
            return Err(CommonsenseError::NoFiles {
                dir: dir.to_path_buf(),
            });
        }
        let mut all = Commonsense::default();
        for path in files {
            let text = std::fs::read_to_string(&path).map_err(|source| CommonsenseError::Io {
                path: path.clone(),
                source,
            })?;
            all.add_yaml(&text, &path)?;
        }
        Ok(all)
    }

    /// Adds the sets of one file's text; `origin` names it in errors.
    pub fn add_yaml(&mut self, text: &str, origin: &Path) -> Result<(), CommonsenseError> {
        let doc: FileDoc = serde_yaml::from_str(text).map_err(|e| CommonsenseError::Parse {
            path: origin.to_path_buf(),
            line: e.location().map(|l| l.line()),
            message: e.to_string(),
        })?;
        for (name, set) in doc.sets {
            if let Some(prev) = self.get(&name.0) {
                return Err(CommonsenseError::Duplicate {
                    name: name.0,
                    first: prev.source.clone(),
                    second: origin.to_path_buf(),
                });
            }
            self.sets.push(RuleSet {
                name: name.0,
                title: set.title.0,
                rules: set.rules.into_iter().map(|t| t.0).collect(),
                context_keywords: set.context_keywords.into_iter().map(|t| t.0).collect(),
                source: origin.to_path_buf(),
            });
        }
        Ok(())
    }

    /// The set called `name`.
    pub fn get(&self, name: &str) -> Option<&RuleSet> {
        self.sets.iter().find(|s| s.name == name)
    }

    /// Every set, in load order.
    pub fn sets(&self) -> &[RuleSet] {
        &self.sets
    }

    /// Fails on the first name that is not a known set (for start-up checks).
    pub fn check_names(&self, names: &[String]) -> Result<(), CommonsenseError> {
        for n in names {
            if self.get(n).is_none() {
                return Err(self.unknown(n));
            }
        }
        Ok(())
    }

    fn unknown(&self, name: &str) -> CommonsenseError {
        CommonsenseError::UnknownSet {
            name: name.to_string(),
            known: self
                .sets
                .iter()
                .map(|s| s.name.as_str())
                .collect::<Vec<_>>()
                .join(", "),
        }
    }

    /// The sets for one query: `requested` when non-empty, else `configured`; then, when
    /// `context` is given, every other set whose keywords occur in it (load order).
    pub fn select(
        &self,
        requested: &[String],
        configured: &[String],
        context: Option<&str>,
    ) -> Result<Vec<&RuleSet>, CommonsenseError> {
        let base = if requested.is_empty() {
            configured
        } else {
            requested
        };
        let mut out: Vec<&RuleSet> = Vec::new();
        for name in base {
            let set = self.get(name).ok_or_else(|| self.unknown(name))?;
            if !out.iter().any(|s| s.name == set.name) {
                out.push(set);
            }
        }
        if let Some(context) = context {
            for set in &self.sets {
                if !out.iter().any(|s| s.name == set.name) && set.matches_context(context) {
                    out.push(set);
                }
            }
        }
        Ok(out)
    }

    /// The text given to the planner: per set a `*****Title:*****` header and `- rule` lines.
    pub fn render(sets: &[&RuleSet]) -> String {
        let mut out = String::new();
        for (i, set) in sets.iter().enumerate() {
            if i > 0 {
                out.push('\n');
            }
            out.push_str(&format!("*****{}:*****\n", set.title));
            for rule in &set.rules {
                out.push_str(&format!("- {rule}\n"));
            }
        }
        out
    }
}

impl fmt::Display for RuleSet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&Commonsense::render(&[self]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Commonsense, CommonsenseError> {
        let mut cs = Commonsense::default();
        cs.add_yaml(text, Path::new("rules/test.yaml"))?;
        Ok(cs)
    }

    fn names(sets: &[&RuleSet]) -> Vec<String> {
        sets.iter().map(|s| s.name.clone()).collect()
    }

    const TWO: &str = "sets:\n  default:\n    title: Traffic rules\n    rules:\n      - Do not collide.\n      - Stay on the road.\n  rain:\n    title: Rain\n    context_keywords: [rain, wet road]\n    rules: [Brake early.]\n";

    #[test]
    fn project_files_load_with_the_five_default_rules() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../params/commonsense");
        let cs = Commonsense::load_dir(&dir).unwrap();
        assert_eq!(cs.get("default").unwrap().rules.len(), 5);
        for name in ["night", "rain", "school_zone", "left_hand_traffic"] {
            assert!(cs.get(name).is_some(), "{name} missing");
        }
    }

    #[test]
    fn render_is_header_then_dash_lines() {
        let cs = parse(TWO).unwrap();
        let sets = cs.select(&[], &["default".into()], None).unwrap();
        assert_eq!(
            Commonsense::render(&sets),
            "*****Traffic rules:*****\n- Do not collide.\n- Stay on the road.\n"
        );
    }

    #[test]
    fn query_sets_replace_configured_ones() {
        let cs = parse(TWO).unwrap();
        let sets = cs
            .select(&["rain".into()], &["default".into()], None)
            .unwrap();
        assert_eq!(names(&sets), ["rain"]);
    }

    #[test]
    fn context_keywords_add_sets_on_whole_words_only() {
        let cs = parse(TWO).unwrap();
        let cfg = ["default".to_string()];
        let sets = cs
            .select(&[], &cfg, Some("Light RAIN, wet road ahead"))
            .unwrap();
        assert_eq!(names(&sets), ["default", "rain"]);
        // "rain" inside "trains" or "drainage" is not the keyword.
        let sets = cs
            .select(&[], &cfg, Some("trains cross near the drainage"))
            .unwrap();
        assert_eq!(names(&sets), ["default"]);
        // A keyword set already selected is not repeated.
        let sets = cs
            .select(&["rain".into(), "rain".into()], &cfg, Some("rain"))
            .unwrap();
        assert_eq!(names(&sets), ["rain"]);
    }

    #[test]
    fn unknown_set_is_named_with_the_known_ones() {
        let cs = parse(TWO).unwrap();
        let err = cs.select(&["snow".into()], &[], None).unwrap_err();
        assert_eq!(
            err.to_string(),
            "unknown commonsense set `snow` (known: default, rain)"
        );
    }

    #[test]
    fn malformed_yaml_names_file_and_line() {
        let text = "sets:\n  default:\n    title: T\n    rules:\n      - ok\n     - bad indent\n";
        let err = parse(text).unwrap_err();
        match &err {
            CommonsenseError::Parse { path, line, .. } => {
                assert_eq!(path, Path::new("rules/test.yaml"));
                assert_eq!(*line, Some(6), "{err}");
            }
            other => panic!("wrong error {other:?}"),
        }
        assert!(
            err.to_string().contains("rules/test.yaml (line 6)"),
            "{err}"
        );
    }

    #[test]
    fn shape_errors_name_the_line() {
        // misspelt field
        let err = parse("sets:\n  default:\n    title: T\n    rulez: [a]\n").unwrap_err();
        assert!(
            matches!(err, CommonsenseError::Parse { line: Some(4), .. }),
            "{err}"
        );
        // empty rule
        let err = parse("sets:\n  default:\n    title: T\n    rules:\n      - ok\n      - ''\n")
            .unwrap_err();
        assert!(
            matches!(err, CommonsenseError::Parse { line: Some(6), .. }),
            "{err}"
        );
        assert!(err.to_string().contains("empty text"), "{err}");
        // no rules
        let err = parse("sets:\n  default:\n    title: T\n    rules: []\n").unwrap_err();
        assert!(err.to_string().contains("at least one rule"), "{err}");
        // bad set name
        let err = parse("sets:\n  Night Rules:\n    title: T\n    rules: [a]\n").unwrap_err();
        assert!(
            matches!(err, CommonsenseError::Parse { line: Some(2), .. }),
            "{err}"
        );
    }

    #[test]
    fn duplicate_set_across_files_names_both() {
        let mut cs = parse(TWO).unwrap();
        let err = cs
            .add_yaml(
                "sets:\n  rain:\n    title: R\n    rules: [x]\n",
                Path::new("rules/other.yaml"),
            )
            .unwrap_err();
        assert_eq!(
            err.to_string(),
            "commonsense set `rain` is defined in both rules/test.yaml and rules/other.yaml"
        );
    }

    #[test]
    fn empty_or_missing_directory_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        assert!(matches!(
            Commonsense::load_dir(dir.path()),
            Err(CommonsenseError::NoFiles { .. })
        ));
        assert!(matches!(
            Commonsense::load_dir(&dir.path().join("nope")),
            Err(CommonsenseError::Io { .. })
        ));
    }
}
