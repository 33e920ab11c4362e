//! A node's `resources = { cpus, mem_gb, gpus, time, local }` table: what the recipe asks of
//! the machine that runs the node, beside `op` and `in`. Every field is optional (the op's
//! defaults fill the rest, in `engine::resources`), and none enters the node's key. `time` is
//! written as Slurm writes it: `MM`, `MM:SS`, `HH:MM:SS`, `D-HH`, `D-HH:MM` or `D-HH:MM:SS`.

use super::recipe_file::expect_table;
use super::sources::Sources;
use super::value::{Item, Value};
use super::{Diagnostic, suggestion::did_you_mean};

/// The fields of a node's `resources` table, each `None` where the recipe leaves the op's.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ResourceRequest {
    pub cpus: Option<u32>,
    pub mem_gb: Option<f64>,
    pub gpus: Option<u32>,
    pub time_s: Option<u64>,
    pub local: Option<bool>,
}

/// The names a `resources` table may hold.
pub const RESOURCE_FIELDS: [&str; 5] = ["cpus", "mem_gb", "gpus", "time", "local"];

/// Reads a node's `resources` table, each error at the field.
pub fn parse_resources(
    sources: &Sources,
    item: &Item,
    node: &str,
) -> Result<ResourceRequest, Diagnostic> {
    let table = expect_table(sources, item, &format!("node.{node}.resources"))?;
    let mut request = ResourceRequest::default();
    for (name, entry) in &table.entries {
        let item = &entry.item;
        let at = |message: String| Diagnostic::at(sources, item.span, message);
        match (name.as_str(), &item.value) {
            ("cpus", Value::Integer(n)) if (1..=4096).contains(n) => request.cpus = Some(*n as u32),
            ("gpus", Value::Integer(n)) if (0..=64).contains(n) => request.gpus = Some(*n as u32),
            ("mem_gb", Value::Integer(n)) if *n > 0 => request.mem_gb = Some(*n as f64),
            ("mem_gb", Value::Float(x)) if x.is_finite() && *x > 0.0 => request.mem_gb = Some(*x),
            ("local", Value::Boolean(b)) => request.local = Some(*b),
            ("time", Value::String(text)) => {
                request.time_s = Some(parse_slurm_time(text).map_err(|why| {
                    at(format!("`time` {why}")).with_hint(
                        "write it as Slurm does: `30` (minutes), `HH:MM:SS` or `D-HH:MM:SS`",
                    )
                })?)
            }
            ("cpus" | "gpus" | "mem_gb" | "local" | "time", _) => {
                return Err(at(format!("`{name}` {}", expected(name))));
            }
            _ => {
                let mut diagnostic = Diagnostic::at(
                    sources,
                    entry.key_span,
                    format!("`resources` has no field `{name}`"),
                );
                diagnostic = match did_you_mean(name, RESOURCE_FIELDS.iter().copied()) {
                    Some(hint) => diagnostic.with_hint(hint),
                    None => diagnostic.with_hint(format!(
                        "the fields are {}",
                        RESOURCE_FIELDS.map(|f| format!("`{f}`")).join(", ")
                    )),
                };
                return Err(diagnostic);
            }
        }
    }
    Ok(request)
}

/// What a field must be, for its error.
fn expected(name: &str) -> &'static str {
    match name {
        "cpus" => "must be a whole number of cores from 1 to 4096",
        "gpus" => "must be a whole number of GPUs from 0 to 64",
        "mem_gb" => "must be a positive number of GiB",
        "local" => "must be `true` or `false`",
        _ => "must be a string such as \"04:00:00\"",
    }
}

/// Seconds of a Slurm time limit (`sbatch --time`): `MM`, `MM:SS`, `HH:MM:SS`, `D-HH`,
/// `D-HH:MM`, `D-HH:MM:SS`.
pub fn parse_slurm_time(text: &str) -> Result<u64, String> {
    let number = |part: &str| -> Result<u64, String> {
        if part.is_empty() || !part.bytes().all(|b| b.is_ascii_digit()) || part.len() > 6 {
            return Err(format!("`{text}` is not a time limit"));
        }
        part.parse::<u64>()
            .map_err(|_| format!("`{text}` is not a time limit"))
    };
    let (days, rest) = match text.split_once('-') {
        Some((d, rest)) => (Some(number(d)?), rest),
        None => (None, text),
    };
    let parts: Vec<u64> = rest.split(':').map(number).collect::<Result<_, _>>()?;
    let seconds = match (days, parts.as_slice()) {
        (None, [m]) => m * 60,
        (None, [m, s]) => m * 60 + s,
        (None, [h, m, s]) => h * 3600 + m * 60 + s,
        (Some(d), [h]) => d * 86_400 + h * 3600,
        (Some(d), [h, m]) => d * 86_400 + h * 3600 + m * 60,
        (Some(d), [h, m, s]) => d * 86_400 + h * 3600 + m * 60 + s,
        _ => return Err(format!("`{text}` is not a time limit")),
    };
    if seconds == 0 {
        return Err("must be longer than 0".into());
    }
    Ok(seconds)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slurm_time_formats_are_read_as_slurm_reads_them() {
        assert_eq!(parse_slurm_time("30"), Ok(1800));
        assert_eq!(parse_slurm_time("0:10"), Ok(10));
        assert_eq!(parse_slurm_time("04:00:00"), Ok(14_400));
        assert_eq!(parse_slurm_time("1-02"), Ok(93_600));
        assert_eq!(parse_slurm_time("1-00:30"), Ok(88_200));
        assert_eq!(parse_slurm_time("2-01:02:03"), Ok(2 * 86_400 + 3723));
        for bad in ["", "1:2:3:4", "a", "-1", "0", "1-", "1.5"] {
            assert!(parse_slurm_time(bad).is_err(), "{bad}");
        }
    }
}
