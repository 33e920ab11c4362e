//! Code fingerprints of the ops, for node keys.
//!
//! An op's fingerprint covers every source file its own file can reach through the crate's
//! import graph (`src/engine/code_graph.rs`: `use` trees, paths in code, macros and attributes,
//! `impl` blocks of its types in other files), engine, store and shared op helpers included,
//! and the data files that code includes (`include_str!`). Comments, doc comments and
//! test-only code are left out, so formatting or a test edit changes no key, while any edit to
//! code an op can run does. Written to `$OUT_DIR/fingerprints.rs` as a table from each file of
//! `src/ops/` (as `file!()` spells it) to the hex digest.

use std::collections::BTreeMap;
use std::fs;
use std::path::Path;

// The graph's test helpers (`with_source`, …) are used by the crate's tests only.
#[allow(dead_code)]
#[path = "src/engine/code_graph.rs"]
mod code_graph;

fn main() {
    println!("cargo:rerun-if-changed=src");
    let mut files = Vec::new();
    collect(Path::new("src"), &mut files);
    let mut sources = BTreeMap::new();
    for file in files {
        let key = file.to_string_lossy().replace('\\', "/");
        let text = fs::read_to_string(&file)
            .unwrap_or_else(|e| panic!("{key}: cannot read the source file: {e}"));
        sources.insert(key, text);
    }
    let mut graph = code_graph::CodeGraph::new(&sources).unwrap_or_else(|e| panic!("{e}"));
    for included in graph.included_files() {
        println!("cargo:rerun-if-changed={included}");
        let bytes = fs::read(&included)
            .unwrap_or_else(|e| panic!("{included}: included by the source, unreadable: {e}"));
        graph.set_data(&included, bytes);
    }

    let mut table = String::from("/// (op source file, fingerprint), sorted by file.\n");
    table.push_str("pub const OP_FINGERPRINTS: &[(&str, &str)] = &[\n");
    for file in sources.keys().filter(|f| f.starts_with("src/ops/")) {
        table.push_str(&format!("    ({file:?}, {:?}),\n", graph.fingerprint(file)));
    }
    table.push_str("];\n");
    let out = std::env::var("OUT_DIR").expect("cargo sets OUT_DIR");
    fs::write(Path::new(&out).join("fingerprints.rs"), table).expect("writable OUT_DIR");
}

fn collect(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    let Ok(entries) = fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        if path.is_dir() {
            collect(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}
