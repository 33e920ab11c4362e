//! Engine overhead: a fully cached `run` of a 1,000-node graph and the `plan` of a
//! 10,000-node graph, each against a named baseline measured in the same run.
//!
//! - cached run (resolve the recipe, compute every key, find every record) vs the floor it
//!   cannot beat: reading and parsing the 1,000 node records it must consult;
//!   also the whole `gra-repro run --quiet` process, for the wall-clock target (< 100 ms);
//! - plan of 10,000 nodes (resolve, check every op's parameters, hash every id, look up the
//!   store) vs parsing the same recipe's TOML text (target: < 1 s).
//!
//! Run: `cargo bench --bench engine`.

use criterion::Criterion;

/// The allocator of the `gra-repro` binary (src/main.rs), so that both figures measure what
/// the command does.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

use gra_repro::engine::execute::{ExecuteOptions, execute};
use gra_repro::engine::progress::{Display, ProgressMode};
use gra_repro::engine::target::{TargetOptions, load_target};
use gra_repro::store::Store;
use std::hint::black_box;
use std::path::Path;
use std::time::{Duration, Instant};

/// A recipe of `count` exec nodes; node i takes node (i−1)/2's output (a binary tree).
fn recipe(count: usize) -> String {
    let mut text = String::new();
    for i in 0..count {
        let input = if i == 0 {
            String::new()
        } else {
            format!("in = {{ parent = \"n{}.out\" }}\n", (i - 1) / 2)
        };
        text.push_str(&format!(
            "[node.n{i}]\nop = \"exec\"\n{input}argv = [\"sh\", \"-c\", \"echo {i} > {{out.out}}\"]\noutputs = {{ out = \"out.txt\" }}\n\n"
        ));
    }
    text
}

fn project(count: usize) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("recipes/scales")).unwrap();
    std::fs::write(dir.path().join("recipes/scales/mini.toml"), "steps = 1\n").unwrap();
    std::fs::write(dir.path().join("recipes/graph.toml"), recipe(count)).unwrap();
    dir
}

fn cached_run(root: &Path, store: &Store) -> usize {
    let registry = gra_repro::ops::registry();
    let target = load_target(
        &registry,
        &root.join("recipes/graph.toml"),
        &TargetOptions::default(),
    )
    .unwrap_or_else(|e| panic!("{}", e.0));
    let display = Display::new(ProgressMode::Quiet);
    let execution = execute(
        &target.graph,
        None,
        &registry,
        store,
        &ExecuteOptions {
            jobs: 2,
            display: &display,
            paranoid: false,
        },
    );
    execution.cached()
}

fn bench_cached_run(c: &mut Criterion) {
    let dir = project(1000);
    let store = Store::open(&dir.path().join("artifacts")).unwrap();
    eprintln!("building the 1,000-node graph once (1,000 processes)…");
    let registry = gra_repro::ops::registry();
    let target = load_target(
        &registry,
        &dir.path().join("recipes/graph.toml"),
        &TargetOptions::default(),
    )
    .unwrap_or_else(|e| panic!("{}", e.0));
    let display = Display::new(ProgressMode::Quiet);
    let built = execute(
        &target.graph,
        None,
        &registry,
        &store,
        &ExecuteOptions {
            jobs: 2,
            display: &display,
            paranoid: false,
        },
    );
    assert_eq!(built.executed(), 1000);
    assert_eq!(cached_run(dir.path(), &store), 1000);

    let records: Vec<_> = std::fs::read_dir(store.version_dir().join("nodes"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    let mut group = c.benchmark_group("cached_run_1000");
    group
        .sample_size(20)
        .measurement_time(Duration::from_secs(4));
    group.bench_function("baseline: read and parse 1,000 records", |b| {
        b.iter(|| {
            for path in &records {
                let bytes = std::fs::read(path).unwrap();
                black_box(serde_json::from_slice::<serde_json::Value>(&bytes).unwrap());
            }
        })
    });
    group.bench_function("gra-repro: resolve + keys + cache hits", |b| {
        b.iter(|| black_box(cached_run(dir.path(), &store)))
    });
    group.finish();
    drop(store);

    // The whole command, as a user runs it.
    let binary = env!("CARGO_BIN_EXE_gra-repro");
    let mut times = Vec::new();
    for _ in 0..10 {
        let started = Instant::now();
        let status = std::process::Command::new(binary)
            .args(["run", "--quiet", "recipes/graph.toml"])
            .current_dir(dir.path())
            .stdout(std::process::Stdio::null())
            .status()
            .unwrap();
        assert!(status.success());
        times.push(started.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    eprintln!(
        "`gra-repro run --quiet` of the cached 1,000-node graph: median {:.1} ms (target < 100 ms)",
        times[times.len() / 2] * 1e3
    );
}

fn bench_plan(c: &mut Criterion) {
    let dir = project(10_000);
    let path = dir.path().join("recipes/graph.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let store = Store::open(&dir.path().join("artifacts")).unwrap();
    let registry = gra_repro::ops::registry();
    let mut group = c.benchmark_group("plan_10000");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(8));
    group.bench_function("baseline: parse the TOML", |b| {
        b.iter(|| black_box(text.parse::<toml::Table>().unwrap()))
    });
    group.bench_function("gra-repro: resolve + plan", |b| {
        b.iter(|| {
            let target = load_target(&registry, &path, &TargetOptions::default())
                .unwrap_or_else(|e| panic!("{}", e.0));
            black_box(gra_repro::engine::plan::plan(&target.graph, &store).unwrap())
        })
    });
    group.finish();
}

fn main() {
    let mut criterion = Criterion::default().configure_from_args();
    bench_cached_run(&mut criterion);
    bench_plan(&mut criterion);
    criterion.final_summary();
}
