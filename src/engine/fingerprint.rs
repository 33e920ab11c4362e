//! Code fingerprints of op files, computed by `build.rs` from the crate's import graph
//! (`code_graph.rs`; see there and `build.rs` for what they cover).

include!(concat!(env!("OUT_DIR"), "/fingerprints.rs"));

/// The fingerprint of an op's source file as `file!()` spells it.
pub fn of(file: &str) -> &'static str {
    let normalized = file.replace('\\', "/");
    OP_FINGERPRINTS
        .iter()
        .find(|(f, _)| f.replace('\\', "/") == normalized)
        .map(|(_, fingerprint)| *fingerprint)
        .unwrap_or_else(|| panic!("no fingerprint for `{file}`: ops must live under src/ops/"))
}
