//! `gra-repro diff A B`: the semantic difference of two recipes, two tables, or two points of
//! tables (`TABLE:ROW/COLUMN`, as `show` names a cell). `--json` prints the
//! `TargetDiff` object: `params` (`path`, `old`, `new`), `changed` (`name`, `op`, `reasons`),
//! `shared`, `only_in_a`, `only_in_b`, `cells` (`table`, `row`, `column`).

use super::ResolveArgs;
use super::common::{CommandResult, Failure, load, print_json, target_options};
use crate::engine::diff::{diff_points, diff_targets};
use crate::engine::target::{TablePoint, load_point};
use std::path::Path;
use std::process::ExitCode;

pub fn diff(a: &Path, b: &Path, resolve: &ResolveArgs, json: bool) -> CommandResult {
    let registry = crate::ops::registry();
    let options = target_options(resolve);
    let points = (
        TablePoint::parse(&a.to_string_lossy()),
        TablePoint::parse(&b.to_string_lossy()),
    );
    let diff = match points {
        (Some(point_a), Some(point_b)) => {
            let load = |point: &TablePoint| {
                load_point(&registry, point, &options)
                    .map_err(|boxed| Failure::Usage(boxed.0.to_string()))
            };
            let (target_a, target_b) = (load(&point_a)?, load(&point_b)?);
            diff_points(&registry, &target_a, &target_b, &options)
        }
        (None, None) => {
            let target_a = load(&registry, a, resolve)?;
            let target_b = load(&registry, b, resolve)?;
            diff_targets(&registry, &target_a, &target_b, &options)
                .map_err(|boxed| Failure::Usage(boxed.0.to_string()))?
        }
        _ => {
            return Err(Failure::Usage(
                "error: compare two files or two points of tables (`TABLE:ROW/COLUMN`), not one of each"
                    .into(),
            ));
        }
    };
    if json {
        print_json(&serde_json::to_value(&diff).expect("serializes"));
        return Ok(ExitCode::SUCCESS);
    }
    println!("parameters ({} differ)", diff.params.len());
    for change in &diff.params {
        println!("  {change}");
    }
    println!("nodes that change ({})", diff.changed.len());
    for node in &diff.changed {
        println!("  {}  [{}]", node.name, node.op);
        for reason in &node.reasons {
            println!("      {reason}");
        }
    }
    println!(
        "nodes shared ({}): {}",
        diff.shared.len(),
        diff.shared.join(", ")
    );
    if !diff.only_in_a.is_empty() {
        println!("only in {}: {}", a.display(), diff.only_in_a.join(", "));
    }
    if !diff.only_in_b.is_empty() {
        println!("only in {}: {}", b.display(), diff.only_in_b.join(", "));
    }
    if !diff.cells.is_empty() {
        println!("table cells that would move ({})", diff.cells.len());
        for cell in &diff.cells {
            println!("  {} › {} › {}", cell.table, cell.row, cell.column);
        }
    }
    Ok(ExitCode::SUCCESS)
}
