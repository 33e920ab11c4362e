//! `gra-repro show FILE:NODE | TABLE:ROW/COLUMN | KEY`: provenance — the chain of nodes, their
//! parameters and digests, the paths of their output objects, and for a `source` node how its
//! files entered the store (`stored   out: 1 file: 1 by reflink (…)`).

use super::common::{
    CommandResult, Failure, load, node_index, open_store, print_json, store_failure,
};
use super::{Cli, ResolveArgs};
use crate::engine::plan::plan;
use crate::engine::provenance::provenance;
use std::path::Path;
use std::process::ExitCode;

pub fn show(cli: &Cli, target: &str, resolve: &ResolveArgs, json: bool) -> CommandResult {
    let Some((file, rest)) = target
        .rsplit_once(':')
        .filter(|(f, _)| Path::new(f).exists())
    else {
        return show_key(cli, target, json);
    };
    let registry = crate::ops::registry();
    let path = Path::new(file);
    let loaded = load(&registry, path, resolve)?;
    let index = node_index(&loaded, file, rest)?;
    let store = open_store(cli, Some(path))?;
    let entries = plan(&loaded.graph, &store).map_err(store_failure)?;
    let chain = provenance(&loaded.graph, &entries, index, &store);
    if json {
        print_json(&serde_json::to_value(&chain).expect("serializes"));
        return Ok(ExitCode::SUCCESS);
    }
    for node in &chain {
        println!("{}  [{}@{}]", node.label, node.op, node.op_version);
        match &node.key {
            Some(key) if node.built => println!("  key      {key}"),
            Some(key) => println!("  key      {key} (not built)"),
            None => println!("  key      (inputs not built yet)"),
        }
        println!(
            "  params   {}",
            crate::engine::canonical::canonical_json(&node.params)
        );
        for (name, from) in &node.inputs {
            println!("  input    {name} ← {from}");
        }
        for (name, digest, path) in &node.outputs {
            println!("  output   {name} = {digest}");
            println!("           {path}");
        }
        if let Some(key) = node.key.as_deref().filter(|_| node.built)
            && let Ok(key) = crate::store::Digest::from_hex(key)
            && let Ok(Some(record)) = store.get_record(&key)
            && let Some(log) = record.log
        {
            print_stored(&store, &log);
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// The `stored …` lines of a node's log: how a `source` node's files entered the store
/// (reflink, hard link or copy; `run --source-mode`).
fn print_stored(store: &crate::store::Store, log: &crate::store::Digest) {
    let text = store.read(log).unwrap_or_default();
    for line in String::from_utf8_lossy(&text).lines() {
        if let Some(how) = line.strip_prefix("stored ") {
            println!("  stored   {how}");
        }
    }
}

fn show_key(cli: &Cli, prefix: &str, json: bool) -> CommandResult {
    if prefix.len() < 6 || !prefix.chars().all(|c| c.is_ascii_hexdigit()) {
        return Err(Failure::Usage(format!(
            "error: `{prefix}` is neither `FILE:NODE`, `TABLE:ROW/COLUMN` nor a key prefix of at least 6 hex digits"
        )));
    }
    let store = open_store(cli, None)?;
    let keys = store.record_keys().map_err(store_failure)?;
    let matches: Vec<_> = keys
        .iter()
        .filter(|k| k.to_string().starts_with(&prefix.to_lowercase()))
        .collect();
    let key = match matches.as_slice() {
        [key] => **key,
        [] => {
            return Err(Failure::Usage(format!(
                "error: no node record has a key starting with `{prefix}`"
            )));
        }
        _ => {
            return Err(Failure::Usage(format!(
                "error: `{prefix}` matches {} keys; give more digits",
                matches.len()
            )));
        }
    };
    let record = store
        .get_record(&key)
        .map_err(store_failure)?
        .expect("listed keys have records");
    if json {
        print_json(&serde_json::to_value(&record).expect("serializes"));
    } else {
        println!("{}  [{}@{}]", record.key, record.op, record.op_version);
        println!(
            "  params   {}",
            crate::engine::canonical::canonical_json(&record.params)
        );
        for (name, digest) in &record.inputs {
            println!("  input    {name} = {digest}");
        }
        for (name, digest) in &record.outputs {
            println!("  output   {name} = {digest}");
            println!(
                "           {}",
                crate::recipe::sources::display_path(&store.object_path(digest))
            );
        }
        if let Some(log) = record.log {
            println!(
                "  log      {}",
                crate::recipe::sources::display_path(&store.object_path(&log))
            );
            print_stored(&store, &log);
        }
    }
    Ok(ExitCode::SUCCESS)
}
