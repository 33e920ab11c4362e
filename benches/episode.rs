//! Episode I/O speed, measured against a named baseline in the same run.
//!
//! Input (written by the bench into a temporary directory): one 300-frame 640×480 teleop
//! episode in the MCAP layout (zstd chunks, PNG frames of a synthetic tabletop with ±4 levels of
//! uniform sensor noise, ~0.5 MB per frame like real camera PNGs), 10 Hz.
//!
//! - `read_and_build_rows`: `read_episode` (decode every frame, resample) +
//!   `build_real_dataset` (96×96 frames, normalized L = 24 chunks, K = 8 waypoints, one row per
//!   transition: `skip_idle = false`, so both sides build the same rows), against its baseline,
//!   the official Python tools doing the same work (`benches/episode_rows_python_baseline.py`:
//!   `mcap` + `mcap-ros2-support` decoding every message of the topics the rows need, PIL
//!   decoding every frame, numpy for resampling, actions, statistics, chunks and waypoints, PIL
//!   for the 96×96 area resize); medians of 5 passes, each from the path;
//! - `iterate_messages`: the Rust scan of every record, against the Python `mcap` reader merely
//!   iterating every message (`benches/mcap_python_baseline.py`);
//! - `load_100_episode_dataset`: `TrainingDataset::load` of a 100-episode dataset file.
//!
//! Run: `cargo bench --bench episode` (the ratio lines need `python3` with `mcap`,
//! `mcap-ros2-support`, `pillow` and `numpy`).

use criterion::{Criterion, criterion_group, criterion_main};
use gra_repro::episode::recording::mcap_scan::{ChunkView, scan_records};
use gra_repro::episode::synthetic::{SyntheticSpec, synthetic_episode};
use gra_repro::episode::{
    ReadOptions, RealDatasetParams, TrainingDataset, WriterOptions, build_real_dataset,
    read_episode, write_episode,
};
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

const CAMERA: &str = "third_person";
const REPEATS: usize = 5;

/// One of the Python baselines' passes over `file`: (its count under `count_key`, median time),
/// or why it could not run.
fn python_baseline(script: &str, file: &Path, count_key: &str) -> Result<(u64, Duration), String> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("benches")
        .join(script);
    let output = Command::new("python3")
        .arg(&script)
        .arg(file)
        .arg(REPEATS.to_string())
        .output()
        .map_err(|e| format!("python3 not runnable: {e}"))?;
    if !output.status.success() {
        return Err(String::from_utf8_lossy(&output.stderr).into_owned());
    }
    let value: serde_json::Value =
        serde_json::from_slice(&output.stdout).map_err(|e| e.to_string())?;
    let runs: Vec<Duration> = value["seconds"]
        .as_array()
        .ok_or("no timings")?
        .iter()
        .filter_map(|v| v.as_f64())
        .map(Duration::from_secs_f64)
        .collect();
    if runs.is_empty() {
        return Err("no timings".into());
    }
    Ok((value[count_key].as_u64().unwrap_or(0), median(runs)))
}

fn median(mut runs: Vec<Duration>) -> Duration {
    runs.sort();
    runs[runs.len() / 2]
}

fn time_median<T>(mut f: impl FnMut() -> T) -> Duration {
    median(
        (0..REPEATS)
            .map(|_| {
                let start = Instant::now();
                std::hint::black_box(f());
                start.elapsed()
            })
            .collect(),
    )
}

/// Counts the messages of a file, reading it from its path (the baseline's work).
fn iterate_messages(file: &Path) -> u64 {
    let bytes = std::fs::read(file).expect("read file");
    let mut count = 0u64;
    scan_records(&bytes, file, ChunkView::RecordsOnly, &mut |record| {
        if let mcap::records::Record::Message { .. } = record {
            count += 1;
        }
        Ok(())
    })
    .expect("scan");
    count
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// Interoperability: the official ROS 2 decoder reads every message of the file (skipped,
/// with the reason, where Python or its packages are missing).
fn ros2_decode_check(file: &Path) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/mcap_python_baseline.py");
    match Command::new("python3")
        .arg(&script)
        .arg(file)
        .arg("--decode")
        .output()
    {
        Ok(out) if out.status.success() => {
            println!(
                "mcap_ros2 decode check: {}",
                String::from_utf8_lossy(&out.stdout).trim()
            )
        }
        Ok(out) => println!(
            "mcap_ros2 decode check skipped: {}",
            String::from_utf8_lossy(&out.stderr)
                .lines()
                .last()
                .unwrap_or("")
        ),
        Err(e) => println!("mcap_ros2 decode check skipped: {e}"),
    }
}

fn bench_episode(c: &mut Criterion) {
    let dir = tempfile::tempdir().expect("temporary directory");
    let file = dir.path().join("episode-300x640x480.mcap");
    let episode = synthetic_episode(&SyntheticSpec {
        steps: 300,
        width: 640,
        height: 480,
        noise_amplitude: 4,
        seed: 1,
        episode_id: "bench-0000".into(),
    });
    write_episode(&file, &episode, CAMERA, &WriterOptions::default()).expect("write episode");
    drop(episode);
    let size = std::fs::metadata(&file).map(|m| m.len()).unwrap_or(0);
    println!(
        "input: {} ({:.1} MiB), {} threads",
        file.display(),
        size as f64 / (1u64 << 20) as f64,
        rayon::current_num_threads()
    );
    let params = RealDatasetParams {
        skip_idle: false,
        ..RealDatasetParams::default()
    };
    let read_and_build = || {
        let (episode, _) = read_episode(&file, &ReadOptions::default()).expect("read");
        let camera = episode.camera.clone();
        build_real_dataset(std::slice::from_ref(&episode), &camera, &params, None).expect("build")
    };

    // 100-episode dataset file: the bench episode's rows under 100 episode ids.
    let rows = read_and_build();
    let mut hundred = rows.clone();
    for _ in 1..100 {
        hundred.append(&rows).expect("append");
    }
    let dataset_file = dir.path().join("real-100.gradset");
    hundred.save(&dataset_file).expect("save dataset");
    let dataset_size = std::fs::metadata(&dataset_file)
        .map(|m| m.len())
        .unwrap_or(0);
    println!(
        "dataset: {} rows per episode, 100 episodes = {} rows, {:.0} MiB",
        rows.len(),
        hundred.len(),
        dataset_size as f64 / (1u64 << 20) as f64
    );
    drop(hundred);

    // Head to head in one run, each the median of 5 passes from the path.
    let messages = iterate_messages(&file);
    let rust_iterate = time_median(|| iterate_messages(&file));
    let rust_full = time_median(read_and_build);
    let load = time_median(|| TrainingDataset::load(&dataset_file).expect("load"));
    println!(
        "rust iterate {messages} messages: {:.1} ms; rust read + rows: {:.1} ms; load 100-episode dataset: {:.1} ms",
        ms(rust_iterate),
        ms(rust_full),
        ms(load)
    );
    ros2_decode_check(&file);
    match python_baseline("mcap_python_baseline.py", &file, "messages") {
        Ok((python_messages, python)) => {
            assert_eq!(
                python_messages, messages,
                "both sides see the same messages"
            );
            println!(
                "python mcap iter_messages: {:.1} ms → iterate speed-up {:.2}×",
                ms(python),
                python.as_secs_f64() / rust_iterate.as_secs_f64(),
            );
        }
        Err(why) => println!("python iterate baseline skipped: {why}"),
    }
    match python_baseline("episode_rows_python_baseline.py", &file, "rows") {
        Ok((python_rows, python)) => {
            assert_eq!(
                python_rows as usize,
                rows.len(),
                "both sides build the same rows"
            );
            println!(
                "python mcap + mcap_ros2 + PIL + numpy read + rows: {:.1} ms → read + rows speed-up {:.2}×",
                ms(python),
                python.as_secs_f64() / rust_full.as_secs_f64()
            );
        }
        Err(why) => println!("python rows baseline skipped: {why}"),
    }

    let mut group = c.benchmark_group("episode");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(4));
    group.bench_function("iterate_messages", |b| b.iter(|| iterate_messages(&file)));
    group.bench_function("read_and_build_rows", |b| b.iter(read_and_build));
    group.bench_function("load_100_episode_dataset", |b| {
        b.iter(|| TrainingDataset::load(&dataset_file).expect("load"))
    });
    group.finish();
}

criterion_group!(benches, bench_episode);
criterion_main!(benches);
