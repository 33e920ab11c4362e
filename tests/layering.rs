//! The layering ARCHITECTURE.md draws, held by tests. Every source file of the library is
//! parsed with `syn` and every path it names is resolved to a module of the crate: `use`
//! trees (grouped, renamed, glob), `crate::`, `self::`, `super::…` and child-module paths in
//! code, types and patterns, paths inside macro arguments, and paths in attribute strings
//! (serde's `default = "…"`). Test code is held to the same rules. The rules:
//!
//! - each layer imports only what the document's diagram draws below it ([`may_use`]):
//!   `cli` → `ops` → `engine` → `recipe` and `store` side by side → domain, with `recipe`
//!   borrowing only the report's table format and `store` importing no other layer;
//! - inside `src/engine/` the files' imports form no circle (test code aside);
//! - no source file outside `src/episode/` is over [`MAX_FILE_LINES`] lines and no function
//!   over [`MAX_FN_LINES`];
//! - every source file ARCHITECTURE.md names exists.

mod imports;
mod sizes;

use imports::{Crate, Use, uses_in};
use sizes::oversized;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// A layer of the crate, in the order of ARCHITECTURE.md's diagram, top to bottom.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Layer {
    Cli,
    Ops,
    Engine,
    Recipe,
    Store,
    Domain,
}

/// The domain libraries (ARCHITECTURE.md, "domain" in the layer diagram).
const DOMAIN: [&str; 11] = [
    "artifact_formats",
    "camera",
    "episode",
    "geometry",
    "hand",
    "image",
    "policy",
    "report",
    "robot",
    "user_files",
    "world",
];

/// The layer of a crate module by its first segment; `None` for the crate root's own items.
fn layer_of(top: &str) -> Option<Layer> {
    match top {
        "cli" => Some(Layer::Cli),
        "ops" => Some(Layer::Ops),
        "engine" => Some(Layer::Engine),
        "recipe" => Some(Layer::Recipe),
        "store" => Some(Layer::Store),
        _ if DOMAIN.contains(&top) => Some(Layer::Domain),
        _ => None,
    }
}

/// Whether code of layer `from` may name module `to` (the first segment of a crate path) of
/// layer `layer`: its own layer, and the arrows of the diagram. `cli` uses everything; `ops`
/// the engine, recipe, store and domain; the engine `recipe` and `store` (and ops only through
/// its `Op` trait and the `Registry` value it is handed); `recipe` and `store` stand side by
/// side and import neither each other nor anything above, `recipe` borrowing from the domain
/// only the report's table format (`TableFormat`, `TableFigure`) that a table file carries;
/// `store` and the domain import no other layer.
fn may_use(from: Layer, layer: Layer, to: &str) -> bool {
    use Layer::*;
    from == layer
        || match from {
            Cli => true,
            Ops => matches!(layer, Engine | Recipe | Store | Domain),
            Engine => matches!(layer, Recipe | Store),
            Recipe => layer == Domain && RECIPE_MAY_NAME.contains(&to),
            Store | Domain => false,
        }
}

/// What test code of the engine may name above it: the op registry, to run real ops.
const REGISTRY: [&str; 2] = ["ops", "registry"];

/// The domain modules `recipe` may name (see [`may_use`]).
const RECIPE_MAY_NAME: [&str; 1] = ["report"];

/// The largest source file, in lines.
const MAX_FILE_LINES: usize = 800;
/// The longest function, in lines from its signature to its closing brace.
const MAX_FN_LINES: usize = 120;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn rust_files(path: &Path, out: &mut Vec<PathBuf>) {
    if path.is_dir() {
        let mut entries: Vec<_> = std::fs::read_dir(path)
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .collect();
        entries.sort();
        for entry in entries {
            rust_files(&entry, out);
        }
    } else if path.extension().is_some_and(|e| e == "rs") {
        out.push(path.to_path_buf());
    }
}

/// The module path of a library file, from its path below `src/`: `engine/graph.rs` →
/// `engine::graph`, `engine/mod.rs` → `engine`, `lib.rs` → the root.
fn module_of(relative: &Path) -> Vec<String> {
    let mut parts: Vec<String> = relative
        .iter()
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    let last = parts.pop().unwrap_or_default();
    let stem = last.trim_end_matches(".rs");
    if stem != "mod" && stem != "lib" {
        parts.push(stem.to_string());
    }
    parts
}

/// The library's files: module path, path from the root, text.
fn library() -> Vec<(Vec<String>, String, String)> {
    let src = root().join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    files
        .into_iter()
        .filter(|f| f.file_name().is_some_and(|n| n != "main.rs"))
        .map(|f| {
            let relative = f.strip_prefix(&src).unwrap();
            let text = std::fs::read_to_string(&f).unwrap();
            (
                module_of(relative),
                f.strip_prefix(root()).unwrap().display().to_string(),
                text,
            )
        })
        .collect()
}

fn krate_of(files: &[(Vec<String>, String, String)]) -> Crate {
    let modules: Vec<(Vec<String>, String)> = files
        .iter()
        .map(|(m, _, t)| (m.clone(), t.clone()))
        .collect();
    Crate::from_files(&modules)
}

/// The layering violations of one file's uses, as `file:line: from → to`.
fn violations(file: &str, uses: &[Use]) -> Vec<String> {
    uses.iter()
        .filter_map(|u| {
            let from = layer_of(u.from.first()?)?;
            let to = layer_of(u.to.first()?)?;
            // A test of the engine may build the op registry to run real ops.
            let registry =
                u.test && from == Layer::Engine && u.to.len() >= 2 && u.to[..2] == REGISTRY;
            (!may_use(from, to, &u.to[0]) && !registry).then(|| {
                format!(
                    "{file}:{}: {} ({from:?}) names {} ({to:?})",
                    u.line,
                    u.from.join("::"),
                    u.to.join("::")
                )
            })
        })
        .collect()
}

#[test]
fn every_layer_imports_only_the_layers_below_it() {
    let files = library();
    let krate = krate_of(&files);
    assert!(
        files.len() > 200,
        "the library's files are found ({})",
        files.len()
    );
    let mut found = Vec::new();
    let mut named = 0;
    for (module, path, text) in &files {
        let uses = uses_in(&krate, module, text);
        named += uses.len();
        found.extend(violations(path, &uses));
    }
    assert!(
        named > 1000,
        "the checker resolves the crate's paths ({named})"
    );
    assert!(
        found.is_empty(),
        "imports against ARCHITECTURE.md's layers:\n{}",
        found.join("\n")
    );
}

/// The file (module path) a crate path lands in: its longest prefix that is a file's module.
fn file_module<'a>(files: &'a BTreeSet<Vec<String>>, to: &[String]) -> Option<&'a Vec<String>> {
    (1..=to.len()).rev().find_map(|n| files.get(&to[..n]))
}

/// The circles (strongly connected sets of two or more files) among the files under `top`,
/// from their non-test imports.
fn circles(top: &str, files: &[(Vec<String>, String, String)]) -> Vec<Vec<String>> {
    let krate = krate_of(files);
    let inside: BTreeSet<Vec<String>> = files
        .iter()
        .map(|(m, _, _)| m.clone())
        .filter(|m| m.first().is_some_and(|t| t == top))
        .collect();
    let mut edges: BTreeMap<Vec<String>, BTreeSet<Vec<String>>> = BTreeMap::new();
    for (module, _, text) in files.iter().filter(|(m, _, _)| inside.contains(m)) {
        for u in uses_in(&krate, module, text)
            .into_iter()
            .filter(|u| !u.test)
        {
            if let Some(to) = file_module(&inside, &u.to)
                && to != module
                // A child's `super::` names its parent's items, not a circle of files.
                && !module.starts_with(to)
            {
                edges.entry(module.clone()).or_default().insert(to.clone());
            }
        }
    }
    // Reachability closure; a circle is a set of files that reach each other.
    let reach = |from: &Vec<String>| {
        let mut seen = BTreeSet::new();
        let mut todo = vec![from.clone()];
        while let Some(at) = todo.pop() {
            for next in edges.get(&at).into_iter().flatten() {
                if seen.insert(next.clone()) {
                    todo.push(next.clone());
                }
            }
        }
        seen
    };
    let reaches: BTreeMap<&Vec<String>, BTreeSet<Vec<String>>> =
        inside.iter().map(|m| (m, reach(m))).collect();
    let mut done = BTreeSet::new();
    let mut out = Vec::new();
    for m in &inside {
        if done.contains(m) || !reaches[m].contains(m) {
            continue;
        }
        let circle: Vec<String> = inside
            .iter()
            .filter(|n| reaches[m].contains(*n) && reaches[*n].contains(m))
            .inspect(|n| {
                done.insert((*n).clone());
            })
            .map(|n| n.join("::"))
            .collect();
        out.push(circle);
    }
    out
}

#[test]
fn the_circle_check_follows_re_exports() {
    let files = |b: &str| -> Vec<(Vec<String>, String, String)> {
        [
            ("engine", ""),
            (
                "engine::a",
                "use super::b::f; pub use super::c::T; pub fn g() {}",
            ),
            ("engine::b", b),
            ("engine::c", "pub struct T;"),
        ]
        .iter()
        .map(|(m, t)| {
            let module = m.split("::").map(str::to_string).collect();
            (module, format!("{m}.rs"), t.to_string())
        })
        .collect()
    };
    // `a::T` is `c::T`: b uses c, not a.
    assert!(circles("engine", &files("use super::a::T; pub fn f() {}")).is_empty());
    let found = circles("engine", &files("pub fn f() { super::a::g(); }"));
    assert_eq!(
        found,
        vec![vec!["engine::a".to_string(), "engine::b".to_string()]]
    );
    // Test code makes no circle.
    let text = "pub fn f() {} #[cfg(test)] mod tests { use super::super::a::g; }";
    assert!(circles("engine", &files(text)).is_empty());
}

#[test]
fn the_engine_files_import_each_other_without_circles() {
    let found = circles("engine", &library());
    assert!(
        found.is_empty(),
        "circles of imports inside src/engine/: {found:?}"
    );
}

#[test]
fn no_file_over_800_lines_and_no_function_over_120() {
    let mut files = Vec::new();
    for dir in ["src", "tests", "benches", "build.rs"] {
        rust_files(&root().join(dir), &mut files);
    }
    let found: Vec<String> = files
        .iter()
        .map(|f| f.strip_prefix(root()).unwrap().display().to_string())
        .flat_map(|path| oversized(&path, &std::fs::read_to_string(root().join(&path)).unwrap()))
        .collect();
    assert!(
        found.is_empty(),
        "split these into named steps:\n{}",
        found.join("\n")
    );
}

/// The checker on in-memory sources: a crate with an engine, a robot and a world module.
fn check(module: &str, text: &str) -> Vec<String> {
    let modules = [
        "engine",
        "engine::op",
        "engine::graph",
        "robot",
        "robot::ik",
        "world",
        "world::evaluate",
        "world::evaluate::x",
        "store",
        "recipe",
        "ops",
        "report",
        "report::table",
    ];
    let files: Vec<(Vec<String>, String)> = modules
        .iter()
        .map(|m| (m.split("::").map(str::to_string).collect(), String::new()))
        .collect();
    let krate = Crate::from_files(&files);
    let module: Vec<String> = module.split("::").map(str::to_string).collect();
    violations("x.rs", &uses_in(&krate, &module, text))
}

#[test]
fn the_check_sees_every_form_of_path() {
    // A grouped import in a domain file.
    let found = check("robot::ik", "use crate::{engine::op, robot};");
    assert_eq!(found.len(), 1, "{found:?}");
    assert!(found[0].contains("names engine::op (Engine)"), "{found:?}");
    // `super::super::` reaching infrastructure, nested groups, renames and globs.
    for text in [
        "use super::super::super::engine::op::Op;",
        "use crate::{robot::{ik, self}, engine::{op::{Op as O}}};",
        "use crate::store::*;",
        "fn f() { let s = crate::store::Store::open(p); }",
        "fn f() -> super::super::super::recipe::Spec { todo!() }",
        "fn f() { println!(\"{}\", crate::ops::registry()); }",
        "#[derive(serde::Deserialize)] struct S { #[serde(default = \"crate::engine::op::x\")] a: u8 }",
        "struct S; mod tests { fn t() { super::super::super::super::ops::x(); } }",
        "fn f() {} fn g() { use crate::cli; }",
    ] {
        let found = check("world::evaluate::x", text);
        assert_eq!(found.len(), 1, "{text}: {found:?}");
    }
    // Code after a test module and inside it counts.
    let found = check(
        "robot",
        "#[cfg(test)] mod tests { use crate::engine::op; }\nfn after() { crate::store::x(); }",
    );
    assert_eq!(found.len(), 2, "{found:?}");
    // Allowed: downward, within the domain, std and dependencies, comments and strings.
    for text in [
        "use crate::{robot::ik, world};\nuse std::path::Path;\n// crate::engine in a comment",
        "fn f() { let s = \"crate::engine::op\"; let p = serde_json::Value::Null; }",
        "use super::super::super::robot::ik;",
    ] {
        assert!(check("world::evaluate::x", text).is_empty(), "{text}");
    }
    assert!(check("ops", "use crate::{engine::op::Op, store, recipe, robot};").is_empty());
    assert_eq!(check("engine::graph", "use crate::ops::registry;").len(), 1);
    assert_eq!(check("store", "use crate::recipe::x;").len(), 1);
    assert_eq!(
        check("recipe", "use crate::{world::x, engine::y};").len(),
        2
    );
    assert!(check("recipe", "use crate::report::table::TableFormat;").is_empty());
    // Test code of the engine may build the registry, and nothing else above it.
    let text = "#[cfg(test)] mod tests { fn t() { crate::ops::registry(); crate::ops::x(); } }";
    assert_eq!(check("engine::graph", text).len(), 1);
    assert_eq!(
        check("engine::graph", "fn f() { crate::ops::registry(); }").len(),
        1
    );
    assert_eq!(
        check("engine::graph", "fn f(r: crate::robot::Arm) {}").len(),
        1
    );
}

/// The `code spans` of a Markdown text that name a Rust source file or a source folder.
fn named_files(markdown: &str) -> Vec<String> {
    markdown
        .split('`')
        .skip(1)
        .step_by(2)
        .filter(|span| {
            !span.contains(' ')
                && (span.ends_with(".rs") || span.starts_with("src/") || span.starts_with("tests/"))
        })
        .map(str::to_string)
        .collect()
}

#[test]
fn every_file_architecture_md_names_exists() {
    let text = std::fs::read_to_string(root().join("ARCHITECTURE.md")).unwrap();
    let mut all = Vec::new();
    for dir in ["src", "tests", "benches"] {
        rust_files(&root().join(dir), &mut all);
    }
    let names = named_files(&text);
    assert!(
        names.len() > 30,
        "the document names files ({})",
        names.len()
    );
    let missing: Vec<&String> = names
        .iter()
        .filter(|name| {
            let name = name.trim_end_matches('/');
            if name.contains('/') {
                // A path from the root, or from `src/` as the document writes module paths.
                !(root().join(name).exists() || root().join("src").join(name).exists())
            } else {
                // A bare file name: a file of the root (`build.rs`) or some source file has it.
                !(root().join(name).is_file()
                    || all.iter().any(|f| f.file_name().is_some_and(|n| n == name)))
            }
        })
        .collect();
    assert!(
        missing.is_empty(),
        "ARCHITECTURE.md names files that do not exist: {missing:?}"
    );
}
