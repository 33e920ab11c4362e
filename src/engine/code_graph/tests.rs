//! Tests of the import graph the op fingerprints are built from.

use super::*;

fn graph(files: &[(&str, &str)]) -> CodeGraph {
    let sources = files
        .iter()
        .map(|(p, t)| (p.to_string(), t.to_string()))
        .collect();
    CodeGraph::new(&sources).unwrap()
}

fn reach(g: &CodeGraph, root: &str) -> Vec<String> {
    g.reachable(root).into_iter().collect()
}

const CRATE: &[(&str, &str)] = &[
    (
        "src/lib.rs",
        "pub mod ops; pub mod robot; pub mod world; pub mod util;",
    ),
    (
        "src/ops/mod.rs",
        "pub mod a; pub mod b; pub mod shared; pub fn registry() { a::A; b::B; }",
    ),
    (
        "src/ops/a.rs",
        "use super::{shared, b as _};\nuse crate::robot::{self, Arm};\n\
         pub struct A;\nfn f() { shared::help(); robot::ik::solve(); let _ = format!(\"{}\", crate::util::x()); }",
    ),
    (
        "src/ops/b.rs",
        "pub struct B; fn g() { crate::world::step(); }",
    ),
    ("src/ops/shared.rs", "pub fn help() {}"),
    (
        "src/robot/mod.rs",
        "pub mod ik; pub mod arm; pub use arm::Arm;\n#[cfg(test)]\nmod tests;",
    ),
    ("src/robot/arm.rs", "pub struct Arm;"),
    ("src/robot/ik.rs", "pub fn solve() {}"),
    ("src/robot/tests.rs", "fn t() { crate::world::step(); }"),
    (
        "src/robot/ext.rs",
        "use super::arm::Arm; impl Arm { pub fn extra(&self) {} }",
    ),
    ("src/world/mod.rs", "pub fn step() {}"),
    ("src/util.rs", "pub fn x() {}"),
];

#[test]
fn grouped_renamed_self_macro_and_impl_edges_are_followed() {
    let g = graph(CRATE);
    assert_eq!(
        reach(&g, "src/ops/a.rs"),
        [
            "src/ops/a.rs",
            "src/ops/b.rs",
            "src/ops/shared.rs",
            "src/robot/arm.rs",
            "src/robot/ext.rs",
            "src/robot/ik.rs",
            "src/robot/mod.rs",
            "src/util.rs",
            "src/world/mod.rs",
        ]
    );
    // The registry names every op; no op reaches it, and the test module is in nothing.
    assert!(!g.reachable("src/ops/b.rs").contains("src/ops/mod.rs"));
    assert!(g.is_test_only("src/robot/tests.rs"));
    assert!(!reach(&g, "src/robot/mod.rs").contains(&"src/robot/tests.rs".to_string()));
}

#[test]
fn comments_docs_and_test_code_leave_the_fingerprint_alone_and_code_moves_it() {
    let g = graph(CRATE);
    let before = g.fingerprint("src/ops/a.rs");
    let same = [
        "// a comment\npub fn solve() {}",
        "/// Documented.\npub fn solve() {}\n#[cfg(test)]\nmod tests { #[test] fn t() {} }",
        "//! Module docs.\npub fn solve() {   }\n#[test]\nfn t() { assert!(true) }",
    ];
    for text in same {
        let edited = g.with_source("src/robot/ik.rs", text).unwrap();
        assert_eq!(edited.fingerprint("src/ops/a.rs"), before, "{text}");
    }
    let moved = g
        .with_source("src/robot/ik.rs", "pub fn solve() { let _ = 1; }")
        .unwrap();
    assert_ne!(moved.fingerprint("src/ops/a.rs"), before);
    // A file the op cannot reach.
    let elsewhere = g
        .with_source(
            "src/ops/mod.rs",
            "pub mod a; pub mod b; pub mod c; pub mod shared;",
        )
        .unwrap();
    assert_eq!(elsewhere.fingerprint("src/ops/a.rs"), before);
}

#[test]
fn included_data_files_enter_the_fingerprint_of_the_code_that_includes_them() {
    let mut g = graph(&[
        ("src/lib.rs", "pub mod robot; pub mod ops;"),
        (
            "src/robot/mod.rs",
            "pub const URDF: &str = include_str!(\"../../robots/arm.urdf\");",
        ),
        (
            "src/ops/a.rs",
            "fn f() -> &'static str { crate::robot::URDF }",
        ),
    ]);
    assert_eq!(
        g.included_files().into_iter().collect::<Vec<_>>(),
        ["robots/arm.urdf"]
    );
    g.set_data("robots/arm.urdf", b"<robot/>".to_vec());
    let before = g.fingerprint("src/ops/a.rs");
    g.set_data("robots/arm.urdf", b"<robot name=\"x\"/>".to_vec());
    assert_ne!(g.fingerprint("src/ops/a.rs"), before);
}

#[test]
fn a_syntax_error_names_the_file_and_line() {
    let sources = [("src/lib.rs".to_string(), "fn f( {".to_string())].into();
    let error = CodeGraph::new(&sources).unwrap_err();
    assert!(error.starts_with("src/lib.rs: line 1"), "{error}");
}

fn this_crate() -> CodeGraph {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut sources = BTreeMap::new();
    let mut stack = vec![root.join("src")];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "rs") {
                let key = path
                    .strip_prefix(root)
                    .unwrap()
                    .to_string_lossy()
                    .replace('\\', "/");
                sources.insert(key, std::fs::read_to_string(&path).unwrap());
            }
        }
    }
    CodeGraph::new(&sources)
        .unwrap()
        .with_boundary(INFRASTRUCTURE)
}

/// Every op's fingerprint moves with an edit to each file it reaches and with no other: the
/// edit appends an item, so the check covers parsing, reduction and reachability together.
#[test]
fn in_this_crate_each_op_moves_with_exactly_the_files_it_reaches() {
    let g = this_crate();
    let ops: Vec<String> = g
        .files()
        .filter(|f| f.starts_with("src/ops/"))
        .map(str::to_string)
        .collect();
    let before: Vec<String> = ops.iter().map(|op| g.fingerprint(op)).collect();
    let reaches: Vec<BTreeSet<String>> = ops.iter().map(|op| g.reachable(op)).collect();
    let sources: BTreeMap<String, String> = {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        g.files()
            .map(|f| {
                (
                    f.to_string(),
                    std::fs::read_to_string(root.join(f)).unwrap(),
                )
            })
            .collect()
    };
    for (file, text) in &sources {
        let edited = g
            .with_source(
                file,
                &format!("{text}\nconst _FINGERPRINT_PROBE: u8 = 0;\n"),
            )
            .unwrap();
        for (i, op) in ops.iter().enumerate() {
            let moved = edited.fingerprint(op) != before[i];
            assert_eq!(
                moved,
                reaches[i].contains(file),
                "{op}: an edit to {file} (reached: {})",
                reaches[i].contains(file)
            );
        }
    }
    // The files the integrity issue found outside every fingerprint, and test code.
    let bc = g.reachable("src/ops/train/bc.rs");
    for needed in [
        "src/ops/model_tree.rs",
        "src/ops/train/mod.rs",
        "src/policy/train_loop.rs",
        "src/policy/kernels/linear.rs",
        "src/policy/kernels/mod.rs",
    ] {
        assert!(bc.contains(needed), "train.bc does not reach {needed}");
    }
    for test_code in ["src/policy/tests.rs", "src/policy/test_data.rs"] {
        assert!(g.is_test_only(test_code), "{test_code}");
        assert!(!bc.contains(test_code));
    }
    // Adding an op edits the registry, which no op reaches.
    for (op, reach) in ops.iter().zip(&reaches) {
        if op != "src/ops/mod.rs" {
            assert!(
                !reach.contains("src/ops/mod.rs"),
                "{op} reaches the registry"
            );
        }
    }
}

#[test]
fn the_boundary_is_neither_hashed_nor_followed() {
    let g = graph(CRATE).with_boundary(&["src/robot/"]);
    assert_eq!(
        reach(&g, "src/ops/a.rs"),
        [
            "src/ops/a.rs",
            "src/ops/b.rs",
            "src/ops/shared.rs",
            "src/util.rs",
            "src/world/mod.rs",
        ]
    );
    let before = g.fingerprint("src/ops/a.rs");
    let edited = g
        .with_source("src/robot/ik.rs", "pub fn solve() { let _ = 1; }")
        .unwrap();
    assert_eq!(edited.fingerprint("src/ops/a.rs"), before);
    // A root beyond the boundary still has its own fingerprint.
    assert_eq!(reach(&g, "src/robot/ik.rs"), ["src/robot/ik.rs"]);
}

/// `text` with a statement added to the body of its first function (free or in an `impl`)
/// that is not test code: an edit of what the function does, not of its shape.
fn with_a_function_body_edited(file: &str, text: &str) -> String {
    use quote::ToTokens;
    let mut parsed = syn::parse_file(text).unwrap();
    let probe: syn::Stmt = syn::parse_quote!(let _fingerprint_probe = 1u8;);
    fn first_body(items: &mut [syn::Item]) -> Option<&mut syn::Block> {
        for item in items {
            if is_test_only(item_attributes(item)) {
                continue;
            }
            match item {
                syn::Item::Fn(f) => return Some(&mut f.block),
                syn::Item::Impl(i) => {
                    for member in &mut i.items {
                        if let syn::ImplItem::Fn(f) = member
                            && !is_test_only(&f.attrs)
                        {
                            return Some(&mut f.block);
                        }
                    }
                }
                _ => {}
            }
        }
        None
    }
    let body = first_body(&mut parsed.items).unwrap_or_else(|| panic!("{file}: no function"));
    body.stmts.insert(0, probe);
    parsed.to_token_stream().to_string()
}

/// The ops whose fingerprint moves when the first function body of `file` is edited.
fn ops_moved_by_an_edit_of(g: &CodeGraph, file: &str) -> BTreeSet<String> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join(file)).unwrap();
    let edited = g
        .with_source(file, &with_a_function_body_edited(file, &text))
        .unwrap();
    g.files()
        .filter(|f| f.starts_with("src/ops/"))
        .filter(|op| edited.fingerprint(op) != g.fingerprint(op))
        .map(str::to_string)
        .collect()
}

/// The scheduler, the recipe parser and the store compute no output: an edit to what their
/// functions do moves no op's key (so no store rebuilds for them), and no op reaches them.
#[test]
fn in_this_crate_an_edit_to_the_engine_the_parser_or_the_store_moves_no_op() {
    let g = this_crate();
    for file in [
        "src/recipe/compose.rs",
        "src/engine/graph.rs",
        "src/engine/schedule.rs",
        "src/engine/run_context.rs",
        "src/store/objects.rs",
        "src/cli/run.rs",
    ] {
        let moved = ops_moved_by_an_edit_of(&g, file);
        assert!(moved.is_empty(), "an edit to {file} moves {moved:?}");
    }
    for op in g.files().filter(|f| f.starts_with("src/ops/")) {
        for reached in g.reachable(op) {
            assert!(
                !INFRASTRUCTURE.iter().any(|p| reached.starts_with(p)),
                "{op} reaches {reached}"
            );
        }
    }
}

/// An edit to the training losses moves exactly the ops that train: the five training ops and
/// the two diagnostics that fit probes on frozen features (and the `mod.rs` files that name
/// them, which are no op's).
#[test]
fn in_this_crate_an_edit_to_the_losses_moves_exactly_the_training_ops() {
    let g = this_crate();
    let moved: BTreeSet<String> = ops_moved_by_an_edit_of(&g, "src/policy/losses.rs")
        .into_iter()
        .filter(|f| !f.ends_with("/mod.rs"))
        .collect();
    let training: BTreeSet<String> = [
        "src/ops/diag/preservation_gap.rs",
        "src/ops/diag/spatial_probe.rs",
        "src/ops/train/bc.rs",
        "src/ops/train/idm.rs",
        "src/ops/train/pretrain.rs",
        "src/ops/train/stage1.rs",
        "src/ops/train/stage2.rs",
    ]
    .into_iter()
    .map(str::to_string)
    .collect();
    assert_eq!(moved, training);
}

/// What the key-semantics version pins is infrastructure of this crate (so no fingerprint
/// already covers it) and exists (`build.rs` refuses a listed file that does not).
#[test]
fn the_key_semantics_files_are_infrastructure_files_of_this_crate() {
    let g = this_crate();
    for file in KEY_SEMANTICS {
        assert!(g.files().any(|f| f == *file), "{file} is not a source file");
        assert!(
            INFRASTRUCTURE.iter().any(|p| file.starts_with(p)),
            "{file} is not infrastructure"
        );
    }
}
