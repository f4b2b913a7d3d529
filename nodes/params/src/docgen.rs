//! Rewrites the generated regions of the docs: the text between
//! `<!-- params:NODE begin -->` and `<!-- params:NODE end -->` becomes the node's
//! parameter table ([`crate::Schema::markdown_table`]); everything else stays as written.

use std::collections::BTreeMap;

/// The begin marker of `node`'s region.
pub fn begin_marker(node: &str) -> String {
    format!("<!-- params:{node} begin -->")
}

/// The end marker of `node`'s region.
pub fn end_marker(node: &str) -> String {
    format!("<!-- params:{node} end -->")
}

/// `text` with every `params:NODE` region replaced by `tables[NODE]`. Fails on a region
/// without its end, or one whose node has no table (a typo in a marker).
pub fn rewrite(text: &str, tables: &BTreeMap<String, String>) -> Result<String, String> {
    const OPEN: &str = "<!-- params:";
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(at) = rest.find(OPEN) {
        let after = &rest[at + OPEN.len()..];
        let Some(name_end) = after.find(" begin -->") else {
            // Not a begin marker (a stray end is caught below): keep it as text.
            let end = at + OPEN.len();
            if after.split_whitespace().nth(1) == Some("end") {
                return Err(format!(
                    "an end marker without its begin: {}",
                    after.lines().next().unwrap_or("")
                ));
            }
            out.push_str(&rest[..end]);
            rest = &rest[end..];
            continue;
        };
        let node = &after[..name_end];
        let table = tables.get(node).ok_or_else(|| {
            format!("a params region for {node:?}, which is no node with a schema")
        })?;
        let begin = begin_marker(node);
        let end = end_marker(node);
        let body_start = at + begin.len();
        let Some(end_at) = rest[body_start..].find(&end) else {
            return Err(format!("{begin} has no {end}"));
        };
        out.push_str(&rest[..body_start]);
        out.push('\n');
        out.push_str(table);
        out.push_str(&end);
        rest = &rest[body_start + end_at + end.len()..];
    }
    out.push_str(rest);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn regions_are_rewritten_and_the_rest_kept() {
        let tables = BTreeMap::from([("a".to_owned(), "| t |\n".to_owned())]);
        let text = "intro\n<!-- params:a begin -->\nold\nrows\n<!-- params:a end -->\noutro\n";
        let new = rewrite(text, &tables).unwrap();
        assert_eq!(
            new,
            "intro\n<!-- params:a begin -->\n| t |\n<!-- params:a end -->\noutro\n"
        );
        assert_eq!(rewrite(&new, &tables).unwrap(), new, "idempotent");
        assert!(
            rewrite("<!-- params:b begin -->\n<!-- params:b end -->", &tables)
                .unwrap_err()
                .contains("\"b\"")
        );
        assert!(rewrite("<!-- params:a begin -->\nno end", &tables)
            .unwrap_err()
            .contains("has no"));
        assert!(rewrite("x <!-- params:a end -->", &tables).is_err());
    }
}
