//! Node keys: blake3 over the canonical JSON of (the engine's key-semantics version, op, op
//! version, code fingerprint, key parameters, the content digest of every input). A rebuilt
//! input with identical bytes leaves every downstream key as it was (early cutoff).

use super::canonical::write_str;
use super::fingerprint::KEY_SEMANTICS_VERSION;
use super::node::GraphNode;
use crate::store::{Digest, hash_bytes};
use serde::Serialize;
use std::collections::BTreeMap;

/// The key of a node whose inputs have these digests.
pub fn node_key(node: &GraphNode, inputs: &BTreeMap<String, Digest>) -> Digest {
    identity_digest(
        node,
        inputs
            .iter()
            .map(|(name, digest)| (name.as_str(), digest.to_string())),
    )
}

/// blake3 over the canonical JSON of `{engine, fingerprint, inputs, op, op_version, params}`
/// (`engine`: [`super::fingerprint::KEY_SEMANTICS_VERSION`]), the
/// inputs given in name order: byte for byte what [`super::canonical::canonical_json`] makes
/// of that object, written directly from the node's canonical parameters (computed once per
/// node) instead of building and sorting a JSON value for every hash. Used for keys and for
/// structural ids.
pub(super) fn identity_digest<'a, V: Serialize>(
    node: &GraphNode,
    inputs: impl Iterator<Item = (&'a str, V)>,
) -> Digest {
    let params = node.params_canonical();
    let mut out = Vec::with_capacity(params.len() + 256);
    out.extend_from_slice(
        format!("{{\"engine\":{KEY_SEMANTICS_VERSION},\"fingerprint\":").as_bytes(),
    );
    write_str(node.fingerprint, &mut out);
    out.extend_from_slice(b",\"inputs\":{");
    for (i, (name, value)) in inputs.enumerate() {
        if i > 0 {
            out.push(b',');
        }
        write_str(name, &mut out);
        out.push(b':');
        serde_json::to_writer(&mut out, &value).expect("writing to a Vec cannot fail");
    }
    out.extend_from_slice(b"},\"op\":");
    write_str(node.op, &mut out);
    out.extend_from_slice(format!(",\"op_version\":{},\"params\":", node.op_version).as_bytes());
    out.extend_from_slice(params.as_bytes());
    out.push(b'}');
    hash_bytes(&out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::canonical::canonical_json;
    use crate::engine::graph::Graph;

    /// The identity written directly must hash exactly as the canonical JSON of the object
    /// it stands for, or every key in every store would change.
    #[test]
    fn the_direct_identity_is_the_canonical_json_of_the_object() {
        let registry = crate::ops::registry();
        let op = registry.get("exec").unwrap();
        let params = serde_json::json!({"argv": ["sh", "-c", "echo \"é\" > {out.out}"],
            "outputs": {"out": "out.txt"}, "timeout_s": 1.5, "env": {"Z": "1", "A": "\u{1}\t"}});
        let prepared = op
            .prepare(&params, &crate::engine::op::PrepareContext::default())
            .unwrap();
        let mut graph = Graph::default();
        let first = graph.insert(GraphNode::new(
            op,
            prepared.clone(),
            BTreeMap::new(),
            "a".into(),
        ));
        let inputs = BTreeMap::from([("b in".to_string(), (first, "out".to_string()))]);
        let second = graph.insert(GraphNode::new(op, prepared, inputs, "b".into()));
        let node = &graph.nodes[second];
        let digests = BTreeMap::from([
            ("b in".to_string(), hash_bytes(b"1")),
            ("a".to_string(), hash_bytes(b"2")),
        ]);
        let expected_key = serde_json::json!({
            "engine": KEY_SEMANTICS_VERSION,
            "op": node.op,
            "op_version": node.op_version,
            "fingerprint": node.fingerprint,
            "params": node.params,
            "inputs": {"a": hash_bytes(b"2").to_string(), "b in": hash_bytes(b"1").to_string()},
        });
        assert_eq!(
            node_key(node, &digests),
            hash_bytes(canonical_json(&expected_key).as_bytes())
        );
        let expected_id = serde_json::json!({
            "engine": KEY_SEMANTICS_VERSION,
            "op": node.op,
            "op_version": node.op_version,
            "fingerprint": node.fingerprint,
            "params": node.params,
            "inputs": {"b in": [graph.nodes[first].id.to_string(), "out"]},
        });
        assert_eq!(node.id, hash_bytes(canonical_json(&expected_id).as_bytes()));
    }
}
