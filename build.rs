//! Code fingerprints of the ops, for node keys.
//!
//! An op's fingerprint is blake3 over its own source file, the `mod.rs` files of the folders
//! above it inside `src/ops/` (less their `mod` declarations and registry lines, so that
//! adding an op changes no other op's keys), and every source file of the domain modules it
//! uses (`crate::NAME`), followed transitively through the modules those use. So editing an op
//! or the domain code it calls changes its keys, while editing an unrelated module does not.
//! The infrastructure (`engine`, `store`, `recipe`, `cli`, `ops`) is not part of any
//! fingerprint: a change there that alters what an op writes must bump that op's VERSION.
//! Written to `$OUT_DIR/fingerprints.rs` as a table from the op's file (as `file!()` spells
//! it) to the hex digest.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

/// Modules no fingerprint follows (see the file's doc comment). Every op names
/// `crate::engine` for its trait; following it (and the recipe, store and report modules the
/// engine names in turn) made any engine edit change every key in every store.
const INFRASTRUCTURE: [&str; 6] = ["engine", "store", "recipe", "cli", "ops", "main"];

fn main() {
    println!("cargo:rerun-if-changed=src");
    let src = Path::new("src");
    let mut files = Vec::new();
    collect(src, &mut files);
    files.sort();

    // Top-level module of each file (`src/robot/ik.rs` → `robot`, `src/image.rs` → `image`).
    let module_of = |path: &Path| -> String {
        let relative = path.strip_prefix(src).expect("under src");
        let first = relative.components().next().expect("non-empty");
        let name = first.as_os_str().to_string_lossy().to_string();
        name.trim_end_matches(".rs").to_string()
    };
    let mut module_files: BTreeMap<String, Vec<PathBuf>> = BTreeMap::new();
    let mut texts: BTreeMap<PathBuf, String> = BTreeMap::new();
    for file in &files {
        module_files
            .entry(module_of(file))
            .or_default()
            .push(file.clone());
        texts.insert(
            file.clone(),
            fs::read_to_string(file).expect("readable source"),
        );
    }
    let uses = |text: &str| -> BTreeSet<String> {
        let mut found = BTreeSet::new();
        for (index, _) in text.match_indices("crate::") {
            let rest = &text[index + "crate::".len()..];
            let name: String = rest
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect();
            if !name.is_empty() {
                found.insert(name);
            }
        }
        found
    };
    let mut module_uses: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (module, paths) in &module_files {
        let entry = module_uses.entry(module.clone()).or_default();
        for path in paths {
            entry.extend(uses(&texts[path]));
        }
    }

    let mut table = String::from("/// (op source file, fingerprint), sorted by file.\n");
    table.push_str("pub const OP_FINGERPRINTS: &[(&str, &str)] = &[\n");
    let ops_dir = src.join("ops");
    for file in files.iter().filter(|f| f.starts_with(&ops_dir)) {
        let mut hasher = blake3::Hasher::new();
        let mut own = vec![file.clone()];
        let mut dir = file.parent();
        while let Some(d) = dir {
            if !d.starts_with(&ops_dir) {
                break;
            }
            let module_file = d.join("mod.rs");
            if module_file != *file && texts.contains_key(&module_file) {
                own.push(module_file);
            }
            dir = d.parent();
        }
        let mut modules = BTreeSet::new();
        let mut queue: Vec<String> = own.iter().flat_map(|f| uses(&texts[f])).collect();
        while let Some(module) = queue.pop() {
            if INFRASTRUCTURE.contains(&module.as_str())
                || !module_files.contains_key(&module)
                || !modules.insert(module.clone())
            {
                continue;
            }
            queue.extend(module_uses[&module].iter().cloned());
        }
        for path in own
            .iter()
            .chain(modules.iter().flat_map(|m| module_files[m].iter()))
        {
            let text = if path != file && path.starts_with(&ops_dir) {
                without_declarations(&texts[path])
            } else {
                texts[path].clone()
            };
            hasher.update(path.to_string_lossy().as_bytes());
            hasher.update(&[0]);
            hasher.update(text.as_bytes());
            hasher.update(&[0]);
        }
        table.push_str(&format!(
            "    ({:?}, {:?}),\n",
            file.to_string_lossy(),
            hasher.finalize().to_hex().as_str()
        ));
    }
    table.push_str("];\n");
    let out = PathBuf::from(std::env::var("OUT_DIR").expect("cargo sets OUT_DIR"));
    fs::write(out.join("fingerprints.rs"), table).expect("writable OUT_DIR");
}

/// A `mod.rs` of `src/ops/` without its `mod` lines and registry entries: what remains is code
/// shared by the ops below it.
fn without_declarations(text: &str) -> String {
    text.lines()
        .filter(|line| {
            let t = line.trim_start();
            !(t.starts_with("pub mod ") || t.starts_with("mod ") || t.starts_with("Typed::<"))
        })
        .collect::<Vec<_>>()
        .join("\n")
}

fn collect(dir: &Path, out: &mut Vec<PathBuf>) {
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
