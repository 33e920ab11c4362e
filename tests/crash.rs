//! A `run` killed at random points (60 times: SIGKILL, SIGTERM, SIGINT) leaves a store in which
//! every object hashes to its name and every record's outputs exist, no program running, and a
//! resumed run finishes with an empty `tmp/` and the same table as a run that was never
//! interrupted.

use crate::support::Project;
use std::time::Duration;

fn crash_project() -> Project {
    let project = Project::new();
    let mut recipe = String::new();
    for i in 0..8 {
        // Each node writes a few megabytes (so kills land inside object writes) and a JSON
        // summary; they depend on each other in a chain of two.
        let input = if i % 2 == 1 {
            format!("in = {{ prev = \"n{}.blob\" }}\n", i - 1)
        } else {
            String::new()
        };
        recipe.push_str(&format!(
            "[node.n{i}]\nop = \"exec\"\n{input}argv = [\"sh\", \"-c\", \"head -c 3000000 /dev/zero | tr '\\\\0' '{c}' > {{out.blob}}; sleep 0.02; echo '{{\\\"value\\\": {i}}}' > {{out.result}}\"]\noutputs = {{ blob = \"blob.bin\", result = \"r.json\" }}\n\n",
            c = (b'a' + i as u8) as char
        ));
    }
    project.write("recipes/chain.toml", &recipe);
    let mut table = String::from("title = \"Crash\"\ncell = \"n7.result\"\n");
    table.push_str("\n[[row]]\nlabel = \"chain\"\nrecipe = \"../recipes/chain.toml\"\n");
    project.write("tables/crash.toml", &table);
    project
}

fn check_store(store: &std::path::Path) {
    let objects = store.join("v1/objects");
    if let Ok(shards) = std::fs::read_dir(&objects) {
        for shard in shards.flatten() {
            for object in std::fs::read_dir(shard.path()).unwrap().flatten() {
                let name = format!(
                    "{}{}",
                    shard.file_name().to_string_lossy(),
                    object.file_name().to_string_lossy()
                );
                let digest = gra_repro::store::hash_file(&object.path()).unwrap();
                assert_eq!(
                    digest.to_string(),
                    name,
                    "object {name} does not hash to its name"
                );
            }
        }
    }
    let opened = gra_repro::store::Store::open(store).unwrap();
    for key in opened.record_keys().unwrap() {
        let record = opened.get_record(&key).unwrap().expect("listed");
        for digest in record.outputs.values() {
            assert!(opened.has(digest), "record {key} names a missing output");
        }
    }
}

#[test]
fn killed_runs_leave_a_consistent_store_and_resume() {
    let project = crash_project();
    // Deterministic "random" kill points (a small LCG), spread over the run.
    // Two in three kills are SIGKILL, the others SIGTERM and SIGINT (caught: the handler kills
    // the exec programs' groups and re-raises).
    let mut state: u64 = 0x9e37_79b9_7f4a_7c15;
    for round in 0..60 {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let delay_ms = 20 + (state >> 33) % 250;
        let mut child = project
            .command(&["run", "--quiet", "tables/crash.toml"])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_millis(delay_ms));
        let signal = match round % 6 {
            1 => libc::SIGTERM,
            4 => libc::SIGINT,
            _ => libc::SIGKILL,
        };
        // SAFETY: kill(2) on our own child's pid.
        unsafe {
            libc::kill(child.id() as i32, signal);
        }
        let _ = child.wait();
        check_store(&project.store());
    }
    // No program outlives the killed runs (each is at most a fraction of a second of work).
    std::thread::sleep(Duration::from_millis(500));
    let marker = project.path().to_string_lossy().to_string();
    let orphans: Vec<String> = std::fs::read_dir("/proc")
        .unwrap()
        .flatten()
        .filter_map(|e| std::fs::read(e.path().join("cmdline")).ok())
        .map(|c| String::from_utf8_lossy(&c).replace('\0', " "))
        .filter(|c| c.contains(&marker))
        .collect();
    assert!(orphans.is_empty(), "processes left behind: {orphans:?}");
    let resumed = project.run(&["run", "tables/crash.toml"]);
    assert!(
        resumed.status.success(),
        "{}",
        String::from_utf8_lossy(&resumed.stderr)
    );
    check_store(&project.store());
    let leftovers: Vec<_> = std::fs::read_dir(project.store().join("v1/tmp"))
        .unwrap()
        .flatten()
        .map(|e| e.file_name())
        .collect();
    assert!(
        leftovers.is_empty(),
        "tmp/ after the resumed run: {leftovers:?}"
    );

    let clean = crash_project();
    let fresh = clean.run(&["run", "tables/crash.toml"]);
    assert_eq!(
        String::from_utf8_lossy(&resumed.stdout),
        String::from_utf8_lossy(&fresh.stdout)
    );
}
