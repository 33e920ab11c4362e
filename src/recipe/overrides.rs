//! `--set path=value` overrides: where a value goes and what it is.
//!
//! A path that starts with `node.` sets a field of a node (`node.policy.anchor_weight=0`); one
//! that starts with `scale.` sets a value of the scale profile; any other path sets a recipe
//! parameter (`n_real=100`, `generator.spatial_error_px=3`). The value is read as TOML
//! (`3`, `0.5`, `true`, `[1, 2]`, `"text"`); anything that is not valid TOML is a string.

use super::diagnostic::Diagnostic;
use super::parse::parse_value;
use super::sources::{Sources, Span};
use super::value::{Item, Value};

/// One override: a dotted path and a spanned value.
#[derive(Clone, Debug, PartialEq)]
pub struct Override {
    pub path: Vec<String>,
    pub path_span: Span,
    pub item: Item,
}

/// Where an override lands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Target {
    Param,
    Scale,
    Node,
}

impl Override {
    pub fn target(&self) -> Target {
        match self.path.first().map(String::as_str) {
            Some("node") => Target::Node,
            Some("scale") => Target::Scale,
            _ => Target::Param,
        }
    }

    /// The dotted path as typed.
    pub fn dotted(&self) -> String {
        self.path.join(".")
    }
}

/// Parses `path=value` from the command line; the text is kept as a pseudo-file so that
/// errors can point into it.
pub fn parse_cli_override(sources: &mut Sources, text: &str) -> Result<Override, Diagnostic> {
    let file = sources.add_virtual("<--set>", text.to_string());
    let Some(eq) = text.find('=') else {
        return Err(Diagnostic::at(
            sources,
            Span {
                file,
                start: 0,
                end: text.len(),
            },
            format!("`--set {text}` has no `=`"),
        )
        .with_hint("write `--set path=value`, for example `--set n_real=100`"));
    };
    let path_text = text[..eq].trim();
    let path_span = Span {
        file,
        start: 0,
        end: eq,
    };
    let path: Vec<String> = path_text.split('.').map(str::to_string).collect();
    if path
        .iter()
        .any(|p| p.is_empty() || p.contains(char::is_whitespace))
    {
        return Err(Diagnostic::at(
            sources,
            path_span,
            format!("`{path_text}` is not a dotted parameter path"),
        )
        .with_hint("write `--set path=value`, for example `--set node.policy.anchor_weight=0`"));
    }
    let value_text = &text[eq + 1..];
    let value_file = sources.add_virtual("<--set value>", value_text.to_string());
    let item = match parse_value(sources, value_file) {
        Ok(item) if !matches!(item.value, Value::Table(_)) => Item {
            value: item.value,
            span: Span {
                file,
                start: eq + 1,
                end: text.len(),
            },
        },
        _ => Item {
            value: Value::String(value_text.to_string()),
            span: Span {
                file,
                start: eq + 1,
                end: text.len(),
            },
        },
    };
    Ok(Override {
        path,
        path_span,
        item,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_are_typed_as_toml_and_strings_otherwise() {
        let mut sources = Sources::new();
        let o = parse_cli_override(&mut sources, "node.policy.anchor_weight=0.5").unwrap();
        assert_eq!(o.target(), Target::Node);
        assert_eq!(o.item.value, Value::Float(0.5));
        let o = parse_cli_override(&mut sources, "task=cup_coaster").unwrap();
        assert_eq!(o.target(), Target::Param);
        assert_eq!(o.item.value, Value::String("cup_coaster".to_string()));
        let o = parse_cli_override(&mut sources, "scale.steps=[1, 2]").unwrap();
        assert_eq!(o.target(), Target::Scale);
        assert!(matches!(o.item.value, Value::Array(_)));
        assert!(parse_cli_override(&mut sources, "no_equals").is_err());
    }
}
