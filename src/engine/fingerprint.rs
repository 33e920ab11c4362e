//! Code fingerprints of op files, computed by `build.rs` from the crate's import graph
//! (`code_graph.rs`; see there and `build.rs` for what they cover), and the version of the
//! engine's own key semantics.
//!
//! An op's fingerprint covers the code that computes its outputs: its file, the domain code it
//! calls and the shared op helpers, never the scheduler, the recipe parser, the store or the
//! command line. What of that machinery decides a key or an output's bytes (canonical JSON,
//! the key's layout, digests, tree manifests, the record format: `code_graph::KEY_SEMANTICS`)
//! is versioned by [`KEY_SEMANTICS_VERSION`], which every key holds; [`KEY_SEMANTICS`] pins
//! the code of each version, and a test fails when that code changes without a new version.

include!(concat!(env!("OUT_DIR"), "/fingerprints.rs"));

/// The version of the engine's key semantics, in every node key (`engine::key`). Raise it,
/// and add a line to [`KEY_SEMANTICS`], when the code of `code_graph::KEY_SEMANTICS` changes;
/// every key moves, every store rebuilds.
pub const KEY_SEMANTICS_VERSION: u32 = 1;

/// Each version of the key semantics with the digest of its code (`KEY_SEMANTICS_CODE`, as
/// `build.rs` computes it), oldest first; the last is the current one.
pub const KEY_SEMANTICS: &[(u32, &str)] = &[(
    1,
    "3399354318fe77f8bae5e3d1982778a3858f1f1d474f38b656ada499e6835489",
)];

/// The fingerprint of an op's source file as `file!()` spells it.
pub fn of(file: &str) -> &'static str {
    let normalized = file.replace('\\', "/");
    OP_FINGERPRINTS
        .iter()
        .find(|(f, _)| f.replace('\\', "/") == normalized)
        .map(|(_, fingerprint)| *fingerprint)
        .unwrap_or_else(|| panic!("no fingerprint for `{file}`: ops must live under src/ops/"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The key semantics' code is the code its version was pinned with: an edit to canonical
    /// JSON, the key's layout, digests, tree manifests or the record format must come with a
    /// new version, or stores would hold entries whose keys no longer mean what they did.
    #[test]
    fn the_key_semantics_code_is_pinned_by_its_version() {
        let (version, pinned) = *KEY_SEMANTICS.last().expect("one version at least");
        assert_eq!(
            version, KEY_SEMANTICS_VERSION,
            "KEY_SEMANTICS_VERSION is not the last entry of KEY_SEMANTICS"
        );
        assert!(
            KEY_SEMANTICS.windows(2).all(|w| w[0].0 < w[1].0),
            "versions rise"
        );
        assert_eq!(
            KEY_SEMANTICS_CODE,
            pinned,
            "the code of the key semantics (code_graph::KEY_SEMANTICS) changed: raise \
             KEY_SEMANTICS_VERSION to {} and add ({}, \"{KEY_SEMANTICS_CODE}\") to \
             KEY_SEMANTICS (every key moves); or undo the change",
            version + 1,
            version + 1
        );
    }
}
