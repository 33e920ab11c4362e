//! Tables whose cells are built for several values of a parameter (`replicates`) and combined
//! by a typed reduce op (`reduce.success`): one instance per replicate, one reduce node per
//! cell, Wilson intervals in the cells and bootstrap intervals of the mean and of the paired
//! delta. The trial logs are written by `exec` nodes, so no training is involved.

use crate::support::Project;

/// A recipe whose node writes an evaluation's trial log of 8 trials: trial `i` succeeds when
/// `i < skill + seed + bonus` (so seeds differ and rows are ordered), from the same
/// initial-state seeds in every row.
const TRIALS_RECIPE: &str = r#"[params]
skill = 2
seed = 0
bonus = 0

# Octal escapes write the braces, which `exec` would read as placeholders.
[node.eval]
op = "exec"
argv = ["sh", "-c", 'n=8; s=$((${skill} + ${seed} + ${bonus})); i=0; sep=""; ( printf "\\173\"method\":\"m\",\"task\":\"cube_pad\",\"source\":\"simulated\",\"trials\":%d,\"successes\":%d,\"success_rate\":0,\"log\":[" $n $s; while [ $i -lt $n ]; do if [ $i -lt $s ]; then o=success; else o=missed_grasp; fi; printf "%s\\173\"trial\":%d,\"seed\":%d,\"outcome\":\"%s\"\\175" "$sep" $i $((100 + i)) $o; sep=","; i=$((i + 1)); done; printf "]\\175" ) > "$0"', "{out.trials}"]
outputs = { trials = "trials.json" }
"#;

const TRIALS_TABLE: &str = r#"title = "Pooled"
columns = { skill = [1, 2] }
column_labels = ["one", "two"]
cell = "eval.trials"
replicates = { seed = "${scale.seeds}" }
reduce = "reduce.success"
format = { value = "{succ}/{n} {rate:.1} [{ci_low:.1}, {ci_high:.1}]", field = "rate", mean = true, delta_vs = "base", intervals = true, bootstrap_resamples = 1000 }

[[row]]
label = "base"
recipe = "../recipes/trials.toml"

[[row]]
label = "better"
recipe = "../recipes/trials.toml"
set = { bonus = 3 }
"#;

fn trials_project() -> Project {
    let project = Project::new();
    project
        .write("recipes/scales/tiny.toml", "seeds = [0, 1]\n")
        .write("recipes/scales/mini.toml", "seeds = [0, 1]\n")
        .write("recipes/trials.toml", TRIALS_RECIPE)
        .write("tables/pooled.toml", TRIALS_TABLE);
    project
}

#[test]
fn replicates_are_pooled_with_intervals_and_a_paired_delta() {
    let project = trials_project();
    insta::assert_snapshot!(
        "replicates_run",
        project.snapshot(&["run", "tables/pooled.toml"])
    );
    // A second run is cached, every replicate and reduce node included.
    let report = project.json(&["--quiet", "run", "--json", "tables/pooled.toml"]);
    assert_eq!(report["executed"], 0);
    let reduces = report["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|n| n["op"] == "reduce.success")
        .count();
    assert_eq!(reduces, 4, "one reduce node per cell");
    let better = &report["table"]["rows"][1];
    assert_eq!(better["cells"][0]["n"], 16);
    assert_eq!(
        better["cells"][0]["replicate_rates"],
        serde_json::json!([50.0, 62.5])
    );
    assert_eq!(better["delta_excludes_zero"], true);
}

#[test]
fn a_scale_override_changes_the_replicates() {
    let project = trials_project();
    let report = project.json(&[
        "--quiet",
        "run",
        "--json",
        "--set",
        "scale.seeds=[0, 1, 2]",
        "tables/pooled.toml",
    ]);
    assert_eq!(report["table"]["rows"][0]["cells"][0]["n"], 24);
}

#[test]
fn replicates_without_reduce_are_an_error() {
    let project = trials_project();
    project.write(
        "tables/pooled.toml",
        &TRIALS_TABLE.replace("reduce = \"reduce.success\"\n", ""),
    );
    insta::assert_snapshot!(
        "replicates_without_reduce",
        project.snapshot(&["plan", "tables/pooled.toml"])
    );
}

#[test]
fn an_unknown_scale_list_is_an_error_with_a_suggestion() {
    let project = trials_project();
    project.write(
        "tables/pooled.toml",
        &TRIALS_TABLE.replace("${scale.seeds}", "${scale.sedes}"),
    );
    insta::assert_snapshot!(
        "replicates_unknown_scale_list",
        project.snapshot(&["plan", "tables/pooled.toml"])
    );
}

#[test]
fn a_row_may_name_its_own_reference() {
    let project = trials_project();
    project.write(
        "tables/pooled.toml",
        &format!(
            "{TRIALS_TABLE}\n[[row]]\nlabel = \"best\"\nrecipe = \"../recipes/trials.toml\"\nset = {{ bonus = 4 }}\ndelta_vs = \"better\"\n"
        ),
    );
    let report = project.json(&["--quiet", "run", "--json", "tables/pooled.toml"]);
    let best = &report["table"]["rows"][2];
    assert_eq!(best["delta_vs"], "better");
    assert_eq!(best["delta"], 12.5);
    project.write(
        "tables/pooled.toml",
        &format!(
            "{TRIALS_TABLE}\n[[row]]\nlabel = \"best\"\nrecipe = \"../recipes/trials.toml\"\ndelta_vs = \"beter\"\n"
        ),
    );
    insta::assert_snapshot!(
        "replicates_unknown_row_reference",
        project.snapshot(&["plan", "tables/pooled.toml"])
    );
}

/// Regression: with replicates a cell is filled by a reduce node, whose id never equals the
/// swapped recipe's cell node; `diff` compared the two and named every cell as moving.
#[test]
fn diff_names_only_the_replicated_cells_that_move() {
    let project = trials_project();
    project.write(
        "recipes/trials_bonus.toml",
        "extends = [\"trials.toml\"]\n[params]\nbonus = 1\n",
    );
    let value = project.json(&[
        "diff",
        "--json",
        "recipes/trials.toml",
        "recipes/trials_bonus.toml",
    ]);
    // Row `better` sets its own bonus, so only the two cells of row `base` move.
    let moved: Vec<(String, String)> = value["cells"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            (
                c["row"].as_str().unwrap().into(),
                c["column"].as_str().unwrap().into(),
            )
        })
        .collect();
    assert_eq!(
        moved,
        [("base".into(), "one".into()), ("base".into(), "two".into())]
    );
}
