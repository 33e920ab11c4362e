//! Properties of node keys: a recipe's ids do not change with TOML key order, whitespace or
//! comments, and do change with any parameter value or any byte of a source file.

use gra_repro::engine::target::{TargetKind, TargetOptions, load_target};
use proptest::prelude::*;
use std::collections::BTreeMap;

/// Node name → id of the recipe at `path`.
fn ids(path: &std::path::Path) -> BTreeMap<String, String> {
    let registry = gra_repro::ops::registry();
    let target = load_target(&registry, path, &TargetOptions::default())
        .unwrap_or_else(|e| panic!("{}", e.0));
    let TargetKind::Recipe { nodes, .. } = &target.kind else {
        panic!("a recipe")
    };
    nodes
        .iter()
        .map(|(name, &i)| (name.clone(), target.graph.nodes[i].id.to_string()))
        .collect()
}

/// A recipe with parameters `params` (in the order given), a source and an exec node, written
/// with the given comment and padding.
fn recipe(params: &[(String, i64)], comment: &str, pad: &str, exec_first: bool) -> String {
    let mut text = format!("# {comment}\n[params]\n");
    for (name, value) in params {
        text.push_str(&format!("{name}{pad}={pad}{value}  # {comment}\n"));
    }
    // argv order is meaningful, so it follows the names, whatever order [params] lists them.
    let mut sorted = params.to_vec();
    sorted.sort();
    let args: Vec<String> = sorted
        .iter()
        .map(|(n, _)| format!("\"{n}=${{{n}}}\""))
        .collect();
    let source = format!("\n[node.data]\n{pad}op = \"source\"\npath = \"data.txt\"\n");
    let exec = format!(
        "\n[node.run]\nin = {{ x = \"data.out\" }}\noutputs = {{ r = \"r.txt\" }}\nop = \"exec\"\nargv = [\"echo\", {}]\n",
        args.join(", ")
    );
    if exec_first {
        text.push_str(&exec);
        text.push_str(&source);
    } else {
        text.push_str(&source);
        text.push_str(&exec);
    }
    text
}

fn params_strategy() -> impl Strategy<Value = Vec<(String, i64)>> {
    proptest::collection::btree_map("[a-z][a-z_]{0,6}", -1000i64..1000, 1..5)
        .prop_map(|m| m.into_iter().collect())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn ids_ignore_order_whitespace_and_comments(
        params in params_strategy(),
        comment in "[ -~]{0,20}",
        pad in "[ \t]{0,3}",
        exec_first in any::<bool>(),
        reverse in any::<bool>(),
    ) {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("data.txt"), "bytes").unwrap();
        let plain = dir.path().join("plain.toml");
        std::fs::write(&plain, recipe(&params, "", " ", false)).unwrap();
        let mut shuffled_params = params.clone();
        if reverse {
            shuffled_params.reverse();
        }
        let shuffled = dir.path().join("shuffled.toml");
        std::fs::write(&shuffled, recipe(&shuffled_params, &comment, &pad, exec_first)).unwrap();
        prop_assert_eq!(ids(&plain), ids(&shuffled));
    }

    #[test]
    fn ids_change_with_any_parameter_value(params in params_strategy(), which in any::<prop::sample::Index>(), delta in 1i64..50) {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("data.txt"), "bytes").unwrap();
        let a = dir.path().join("a.toml");
        std::fs::write(&a, recipe(&params, "", " ", false)).unwrap();
        let mut changed = params.clone();
        let i = which.index(changed.len());
        changed[i].1 += delta;
        let b = dir.path().join("b.toml");
        std::fs::write(&b, recipe(&changed, "", " ", false)).unwrap();
        let (ids_a, ids_b) = (ids(&a), ids(&b));
        prop_assert_eq!(&ids_a["data"], &ids_b["data"]);
        prop_assert_ne!(&ids_a["run"], &ids_b["run"]);
    }

    #[test]
    fn ids_change_with_any_source_byte(content in proptest::collection::vec(any::<u8>(), 1..64), which in any::<prop::sample::Index>(), flip in 1u8..=255) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.toml");
        std::fs::write(&path, recipe(&[("k".to_string(), 1)], "", " ", false)).unwrap();
        std::fs::write(dir.path().join("data.txt"), &content).unwrap();
        let before = ids(&path);
        let mut edited = content.clone();
        let i = which.index(edited.len());
        edited[i] ^= flip;
        std::fs::write(dir.path().join("data.txt"), &edited).unwrap();
        let after = ids(&path);
        prop_assert_ne!(&before["data"], &after["data"]);
        prop_assert_ne!(&before["run"], &after["run"]);
    }
}

/// An exec node's key is its argv, outputs, environment, inputs, the exec op's VERSION and
/// the engine's key-semantics version, never gra-repro's code: this id is the same for every
/// build of gra-repro whatever `src/ops/exec.rs` or the sandbox say, and moves only when one
/// of those versions (or the node's parameters) does. When it fails after a deliberate change
/// of the exec op's meaning, raise its VERSION and pin the new id here.
#[test]
fn an_exec_node_is_keyed_by_its_program_and_versions_not_by_gra_repros_code() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("exec.toml");
    std::fs::write(
        &path,
        "[node.run]\nop = \"exec\"\nargv = [\"echo\", \"x\"]\noutputs = { r = \"r.txt\" }\n",
    )
    .unwrap();
    assert_eq!(
        ids(&path)["run"],
        "aa4f2900dceb0852e00708381808ddbe5fb4ec459f0c7e8b1cab7c98d070b253"
    );
    assert_eq!(
        (
            gra_repro::engine::fingerprint::KEY_SEMANTICS_VERSION,
            gra_repro::ops::registry().get("exec").unwrap().version()
        ),
        (1, 1),
        "a version moved: pin the new id above"
    );
}
