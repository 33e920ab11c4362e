//! Fuzzing the readers of user files as tests: the MCAP episode reader, the rosbag2
//! `metadata.yaml` reader, the LeRobot (Parquet) dataset reader, the reader mapping and the
//! recipe parser each see `PROPTEST_CASES` (default 10,000, what CI runs) mutants of valid
//! files (flipped, overwritten, inserted, deleted and duplicated bytes, truncations, and
//! lengths set to huge values, little-endian and as varints): no panic, no abort, no case running past 10 s, and every error
//! naming the file it is about (the text formats also its line and column).
//!
//! Each target runs in a child process of this test binary (the same test, re-run with
//! `GRA_FUZZ_CHILD` set) under an address-space limit of 1 GiB (`setrlimit(RLIMIT_AS)`), so
//! an allocation driven by a file's header fails the test as an abort instead of swapping the
//! machine; a watchdog thread in the child aborts it, naming the input it left in the temp
//! folder, when one case runs past 10 s.

use crate::fuzz_recipes::{apply as apply_text, mutation as text_mutation};
use gra_repro::episode::recording::mcap_writer::{
    ChunkCompression, WriterOptions, episode_to_mcap_bytes,
};
use gra_repro::episode::synthetic::{SyntheticSpec, synthetic_episode};
use gra_repro::episode::{EpisodeMapping, ReadOptions, read_episode_bytes};
use proptest::prelude::*;
use proptest::test_runner::{Config, TestCaseError, TestRunner};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// The address space a fuzzing child may use.
const ADDRESS_SPACE_BYTES: u64 = 1 << 30;

/// The longest one case may take.
const CASE_LIMIT: Duration = Duration::from_secs(10);

/// `PROPTEST_CASES`, else 10,000.
fn cases() -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|text| text.parse().ok())
        .unwrap_or(10_000)
}

/// Runs `target` in a child of this test binary limited to [`ADDRESS_SPACE_BYTES`]; in the
/// child (`GRA_FUZZ_CHILD` names the test), runs `fuzz` itself.
pub(crate) fn limited(test: &str, fuzz: impl FnOnce()) {
    if std::env::var("GRA_FUZZ_CHILD").as_deref() == Ok(test) {
        fuzz();
        return;
    }
    use std::os::unix::process::CommandExt;
    let mut command = std::process::Command::new(std::env::current_exe().unwrap());
    command
        .args(["--exact", test, "--test-threads=1", "--nocapture"])
        .env("GRA_FUZZ_CHILD", test)
        // glibc reserves 64 MiB of address space per malloc arena; two are enough here.
        .env("MALLOC_ARENA_MAX", "2");
    // SAFETY: setrlimit(2) between fork and exec touches only the child's limits.
    unsafe {
        command.pre_exec(|| {
            let limit = libc::rlimit {
                rlim_cur: ADDRESS_SPACE_BYTES,
                rlim_max: ADDRESS_SPACE_BYTES,
            };
            if libc::setrlimit(libc::RLIMIT_AS, &limit) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let started = Instant::now();
    let output = command.output().unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(
        output.status.success(),
        "{test} under a 1 GiB address-space limit ended with {}:\n{text}",
        output.status
    );
    assert!(
        text.contains("1 passed"),
        "{test}: the child ran no test:\n{text}"
    );
    eprintln!(
        "{test}: {} cases in {:.1} s under a 1 GiB address-space limit",
        cases(),
        started.elapsed().as_secs_f64()
    );
}

/// When the running case started (milliseconds since the watchdog's start, 0 between cases),
/// and its input.
static CASE_STARTED_MS: AtomicU64 = AtomicU64::new(0);
static CASE_INPUT: Mutex<Vec<u8>> = Mutex::new(Vec::new());

/// Runs `property` on `cases()` values of `strategy`, each case watched: past
/// [`CASE_LIMIT`] the process aborts, leaving the input in the temp folder. `input` gives a
/// case's bytes for that file.
fn run_cases<S: Strategy>(
    name: &str,
    strategy: S,
    input: impl Fn(&S::Value) -> Vec<u8>,
    property: impl Fn(S::Value) -> Result<(), TestCaseError>,
) {
    let origin = Instant::now();
    let hang_file = std::env::temp_dir().join(format!("gra-fuzz-hang-{name}.bin"));
    {
        let hang_file = hang_file.clone();
        std::thread::spawn(move || {
            loop {
                std::thread::sleep(Duration::from_millis(200));
                let started = CASE_STARTED_MS.load(Ordering::SeqCst);
                let now = origin.elapsed().as_millis() as u64;
                if started != 0 && now.saturating_sub(started) > CASE_LIMIT.as_millis() as u64 {
                    let bytes = CASE_INPUT.lock().map(|b| b.clone()).unwrap_or_default();
                    let _ = std::fs::write(&hang_file, &bytes);
                    eprintln!(
                        "a case ran past {} s; its input is in {}",
                        CASE_LIMIT.as_secs(),
                        hang_file.display()
                    );
                    std::process::abort();
                }
            }
        });
    }
    let mut runner = TestRunner::new(Config {
        cases: cases(),
        failure_persistence: None,
        ..Config::default()
    });
    let result = runner.run(&strategy, |value| {
        *CASE_INPUT.lock().unwrap() = input(&value);
        CASE_STARTED_MS.store(origin.elapsed().as_millis().max(1) as u64, Ordering::SeqCst);
        let outcome = property(value);
        CASE_STARTED_MS.store(0, Ordering::SeqCst);
        CASES_RUN.fetch_add(1, Ordering::SeqCst);
        outcome
    });
    if let Err(error) = result {
        panic!("{name}: {error}");
    }
    let run = CASES_RUN.load(Ordering::SeqCst);
    eprintln!("{name}: {run} cases run");
    assert!(run >= u64::from(cases()), "{name}: only {run} cases ran");
}

static CASES_RUN: AtomicU64 = AtomicU64::new(0);

/// A byte-level mutation of a binary file.
#[derive(Clone, Debug)]
enum ByteMutation {
    Flip {
        at: usize,
        bit: u8,
    },
    Set {
        at: usize,
        value: u8,
    },
    /// A little-endian u32 or u64 length field set to a huge value.
    Huge {
        at: usize,
        wide: bool,
    },
    /// Five bytes set to the varint of 2³² (zigzag 2³¹): a huge Thrift or protobuf size.
    HugeVarint {
        at: usize,
    },
    Insert {
        at: usize,
        bytes: Vec<u8>,
    },
    Delete {
        at: usize,
        len: usize,
    },
    Truncate {
        at: usize,
    },
    Duplicate {
        at: usize,
        len: usize,
    },
}

fn byte_mutation() -> impl Strategy<Value = ByteMutation> {
    prop_oneof![
        4 => (any::<usize>(), 0u8..8).prop_map(|(at, bit)| ByteMutation::Flip { at, bit }),
        3 => (any::<usize>(), any::<u8>()).prop_map(|(at, value)| ByteMutation::Set { at, value }),
        2 => (any::<usize>(), any::<bool>()).prop_map(|(at, wide)| ByteMutation::Huge { at, wide }),
        1 => any::<usize>().prop_map(|at| ByteMutation::HugeVarint { at }),
        1 => (any::<usize>(), proptest::collection::vec(any::<u8>(), 1..16))
            .prop_map(|(at, bytes)| ByteMutation::Insert { at, bytes }),
        1 => (any::<usize>(), 1usize..64).prop_map(|(at, len)| ByteMutation::Delete { at, len }),
        1 => any::<usize>().prop_map(|at| ByteMutation::Truncate { at }),
        1 => (any::<usize>(), 1usize..256).prop_map(|(at, len)| ByteMutation::Duplicate { at, len }),
    ]
}

fn mutate(bytes: &[u8], mutations: &[ByteMutation]) -> Vec<u8> {
    let mut out = bytes.to_vec();
    for mutation in mutations {
        let at = |at: usize, out: &Vec<u8>| at % (out.len() + 1);
        match mutation {
            ByteMutation::Flip { at: a, bit } => {
                if !out.is_empty() {
                    let i = a % out.len();
                    out[i] ^= 1 << bit;
                }
            }
            ByteMutation::Set { at: a, value } => {
                if !out.is_empty() {
                    let i = a % out.len();
                    out[i] = *value;
                }
            }
            ByteMutation::Huge { at: a, wide } => {
                let width = if *wide { 8 } else { 4 };
                if out.len() >= width {
                    let i = a % (out.len() - width + 1);
                    let huge: &[u8] = if *wide {
                        &[0, 0, 0, 0x80, 0, 0, 0, 0]
                    } else {
                        &[0, 0, 0, 0x80]
                    };
                    out[i..i + width].copy_from_slice(huge);
                }
            }
            ByteMutation::HugeVarint { at: a } => {
                if out.len() >= 5 {
                    let i = a % (out.len() - 4);
                    out[i..i + 5].copy_from_slice(&[0x80, 0x80, 0x80, 0x80, 0x10]);
                }
            }
            ByteMutation::Insert { at: a, bytes } => {
                let i = at(*a, &out);
                out.splice(i..i, bytes.iter().copied());
            }
            ByteMutation::Delete { at: a, len } => {
                let i = at(*a, &out);
                let end = (i + len).min(out.len());
                out.drain(i..end);
            }
            ByteMutation::Truncate { at: a } => {
                let i = at(*a, &out);
                out.truncate(i);
            }
            ByteMutation::Duplicate { at: a, len } => {
                let i = at(*a, &out);
                let end = (i + len).min(out.len());
                let copy = out[i..end].to_vec();
                out.splice(end..end, copy);
            }
        }
    }
    out
}

fn mutations() -> impl Strategy<Value = Vec<ByteMutation>> {
    proptest::collection::vec(byte_mutation(), 1..5)
}

/// Small valid episodes written every way the writer can (chunked or not, zstd, lz4 or
/// none, with or without summary).
fn mcap_seeds() -> Vec<Vec<u8>> {
    let episode = synthetic_episode(&SyntheticSpec {
        steps: 4,
        width: 8,
        height: 6,
        ..SyntheticSpec::default()
    });
    let mut seeds = Vec::new();
    for compression in [
        ChunkCompression::Zstd,
        ChunkCompression::Lz4,
        ChunkCompression::None,
    ] {
        for (chunked, summary) in [(true, true), (false, false)] {
            let options = WriterOptions {
                compression,
                chunked,
                summary,
                chunk_size_bytes: 2 << 10,
                ..Default::default()
            };
            let bytes = episode_to_mcap_bytes(
                &episode,
                gra_repro::episode::recording::layout::DEFAULT_CAMERA,
                &options,
            )
            .unwrap();
            if !chunked && !summary {
                seeds.push(without_data_crc(&bytes));
            }
            seeds.push(bytes);
        }
    }
    seeds
}

/// An unchunked file with its data-section CRC set to 0 ("not computed"), so that mutants
/// of its messages reach the message decoders instead of failing the CRC. The file ends in
/// DataEnd (opcode, u64 length 4, u32 CRC), Footer (opcode, u64 length 20, 20 bytes), magic.
fn without_data_crc(bytes: &[u8]) -> Vec<u8> {
    let mut out = bytes.to_vec();
    let data_end = out.len() - 8 - (1 + 8 + 20) - (1 + 8 + 4);
    assert_eq!(
        out[data_end], 0x0f,
        "the file ends in DataEnd, Footer, magic"
    );
    out[data_end + 9..data_end + 13].fill(0);
    out
}

#[test]
fn mcap_reader() {
    limited("fuzz_readers::mcap_reader", || {
        let seeds = mcap_seeds();
        let file = Path::new("fuzz.mcap");
        let options = ReadOptions::default();
        run_cases(
            "mcap_reader",
            (0..seeds.len(), mutations()),
            |(seed, changes)| mutate(&seeds[*seed], changes),
            |(seed, changes)| {
                let bytes = mutate(&seeds[seed], &changes);
                for result in [
                    read_episode_bytes(&bytes, file, &options).map(|_| ()),
                    gra_repro::episode::mcap_info_bytes(&bytes, file).map(|_| ()),
                ] {
                    if let Err(error) = result {
                        let text = error.to_string();
                        prop_assert!(text.contains("fuzz.mcap"), "{text}");
                    }
                }
                Ok(())
            },
        );
    });
}

const METADATA: &str = "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n  \
     duration:\n    nanoseconds: 1000\n  relative_file_paths:\n    - demo_0.mcap\n    - \
     'demo_1.mcap'\n  files:\n    - path: demo_0.mcap\n      message_count: 3\n";

#[test]
fn rosbag2_metadata_reader() {
    limited("fuzz_readers::rosbag2_metadata_reader", || {
        let dir = tempfile::tempdir().unwrap();
        let bag = dir.path().join("bag");
        std::fs::create_dir(&bag).unwrap();
        for name in ["demo_0.mcap", "demo_1.mcap"] {
            std::fs::write(bag.join(name), b"").unwrap();
        }
        let bag_text = bag.display().to_string();
        run_cases(
            "rosbag2_metadata_reader",
            proptest::collection::vec(text_mutation(), 1..5),
            |changes| apply_text(METADATA, changes).into_bytes(),
            |changes| {
                std::fs::write(bag.join("metadata.yaml"), apply_text(METADATA, &changes)).unwrap();
                for result in [
                    gra_repro::episode::recording::rosbag2_folder::rosbag2_files(&bag).map(|_| ()),
                    gra_repro::episode::recording::rosbag2_folder::outside_reference(&bag),
                ] {
                    if let Err(error) = result {
                        let text = error.to_string();
                        prop_assert!(text.contains(&bag_text), "{text}");
                    }
                }
                Ok(())
            },
        );
    });
}

/// A LeRobot dataset written by gra-repro, and its data file's path inside it.
pub(crate) fn lerobot_seed(dir: &Path) -> PathBuf {
    use gra_repro::episode::dataset::lerobot::writer::{ExportOptions, write_lerobot_dataset};
    let episodes: Vec<_> = (0..2)
        .map(|seed| {
            synthetic_episode(&SyntheticSpec {
                steps: 3,
                width: 4,
                height: 4,
                seed,
                episode_id: format!("ep-{seed}"),
                ..SyntheticSpec::default()
            })
        })
        .collect();
    let camera = episodes[0].camera.clone();
    write_lerobot_dataset(dir, &episodes, &camera, &ExportOptions::default()).unwrap();
    dir.join("data/chunk-000/file-000.parquet")
}

#[test]
fn lerobot_reader() {
    limited("fuzz_readers::lerobot_reader", || {
        let dir = tempfile::tempdir().unwrap();
        let dataset = dir.path().join("dataset");
        let data_file = lerobot_seed(&dataset);
        let episodes_file = dataset.join("meta/episodes/chunk-000/file-000.parquet");
        let seeds = [
            std::fs::read(&data_file).unwrap(),
            std::fs::read(&episodes_file).unwrap(),
        ];
        let dataset_text = dataset.display().to_string();
        run_cases(
            "lerobot_reader",
            (0..seeds.len(), mutations()),
            |(seed, changes)| mutate(&seeds[*seed], changes),
            |(seed, changes)| {
                let target = if seed == 0 {
                    &data_file
                } else {
                    &episodes_file
                };
                std::fs::write(target, mutate(&seeds[seed], &changes)).unwrap();
                let result = gra_repro::episode::dataset::lerobot::reader::read_lerobot_dataset(
                    &dataset, None,
                );
                std::fs::write(target, &seeds[seed]).unwrap();
                if let Err(error) = result {
                    let text = error.to_string();
                    prop_assert!(text.contains(&dataset_text), "{text}");
                }
                Ok(())
            },
        );
    });
}

#[test]
fn mapping_reader() {
    limited("fuzz_readers::mapping_reader", || {
        let shipped = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/mappings/fr3_realsense_d435.toml"
        ))
        .unwrap();
        let file = Path::new("fuzz-mapping.toml");
        run_cases(
            "mapping_reader",
            proptest::collection::vec(text_mutation(), 1..5),
            |changes| apply_text(&shipped, changes).into_bytes(),
            |changes| {
                let text = apply_text(&shipped, &changes);
                if let Err(error) = EpisodeMapping::from_toml(&text, file) {
                    let located = error
                        .strip_prefix("fuzz-mapping.toml:")
                        .and_then(|rest| rest.split_once(':'))
                        .is_some_and(|(line, rest)| {
                            line.parse::<usize>().is_ok()
                                && rest
                                    .split(':')
                                    .next()
                                    .is_some_and(|c| c.parse::<usize>().is_ok())
                        });
                    prop_assert!(located, "{error}");
                }
                Ok(())
            },
        );
    });
}

#[test]
fn recipe_parser() {
    limited("fuzz_readers::recipe_parser", || {
        let files = crate::fuzz_recipes::shipped();
        run_cases(
            "recipe_parser",
            (
                any::<usize>(),
                proptest::collection::vec(text_mutation(), 1..4),
            ),
            |(index, changes)| apply_text(&files[index % files.len()].1, changes).into_bytes(),
            |(index, changes)| crate::fuzz_recipes::parse_and_resolve(index, &changes),
        );
    });
}
