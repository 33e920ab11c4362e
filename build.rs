//! Code fingerprints of the ops, for node keys.
//!
//! An op's fingerprint covers every source file its own file can reach through the crate's
//! import graph (`src/engine/code_graph.rs`: `use` trees, paths in code, macros and attributes,
//! `impl` blocks of its types in other files) short of the infrastructure (`INFRASTRUCTURE`
//! there: the scheduler, the store, the recipe parser and the command line, which compute no
//! output), shared op helpers and domain code included, and the data files that code includes
//! (`include_str!`). Comments, doc comments and test-only code are left out, so formatting or
//! a test edit changes no key, while any edit to code an op can run to compute its outputs
//! does. Written to `$OUT_DIR/fingerprints.rs` as a table from each file of `src/ops/` (as
//! `file!()` spells it) to the hex digest, with the digest of the key-semantics files
//! (`KEY_SEMANTICS`), which `engine::fingerprint` pins to its version.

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
    let mut graph = code_graph::CodeGraph::new(&sources)
        .unwrap_or_else(|e| panic!("{e}"))
        .with_boundary(code_graph::INFRASTRUCTURE);
    for file in code_graph::KEY_SEMANTICS {
        assert!(
            sources.contains_key(*file),
            "{file}: listed in KEY_SEMANTICS (src/engine/code_graph.rs) but not a source file; \
             update the list where the code moved"
        );
    }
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
    table.push_str("/// blake3 over the reduced code of the key-semantics files, as built.\n");
    let semantics = graph.digest_of(code_graph::KEY_SEMANTICS.iter().map(|f| f.to_string()));
    table.push_str(&format!(
        "pub const KEY_SEMANTICS_CODE: &str = {semantics:?};\n"
    ));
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
