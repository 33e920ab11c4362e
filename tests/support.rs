//! A test project and a command runner with snapshot filters.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The gra-repro binary the tests run: `GRA_REPRO_BIN` if set (CI runs the exec isolation
/// tests as an unprivileged user on a copy it can reach), else the one cargo built.
pub fn binary() -> PathBuf {
    std::env::var_os("GRA_REPRO_BIN")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_BIN_EXE_gra-repro")))
}

/// A temporary project: `recipes/scales/{tiny,mini}.toml` and whatever a test writes.
pub struct Project {
    pub dir: tempfile::TempDir,
}

impl Project {
    pub fn new() -> Self {
        let dir = tempfile::tempdir().expect("temp dir");
        let project = Self { dir };
        project.write("recipes/scales/tiny.toml", "steps = 1\n");
        project.write("recipes/scales/mini.toml", "steps = 3\n");
        project
    }

    pub fn path(&self) -> &Path {
        self.dir.path()
    }

    pub fn write(&self, relative: &str, text: &str) -> &Self {
        let path = self.path().join(relative);
        std::fs::create_dir_all(path.parent().expect("has a parent")).expect("mkdir");
        std::fs::write(path, text).expect("write");
        self
    }

    pub fn store(&self) -> PathBuf {
        self.path().join("artifacts")
    }

    /// Runs `gra-repro ARGS` in the project folder, with no progress bars.
    pub fn run(&self, args: &[&str]) -> Output {
        self.command(args).output().expect("the binary runs")
    }

    /// Runs `gra-repro ARGS`, which must succeed, and parses its stdout as JSON.
    pub fn json(&self, args: &[&str]) -> serde_json::Value {
        let output = self.run(args);
        assert!(
            output.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&output.stderr)
        );
        serde_json::from_slice(&output.stdout).expect("JSON on stdout")
    }

    pub fn command(&self, args: &[&str]) -> Command {
        let mut command = Command::new(binary());
        command
            .args(args)
            .current_dir(self.path())
            .env_remove("GRA_REPRO_STORE")
            .env("NO_COLOR", "1");
        command
    }

    /// The snapshot text of a run (one node at a time, so lines come in a fixed order):
    /// status, stdout, stderr, filtered.
    pub fn snapshot(&self, args: &[&str]) -> String {
        let mut all = vec!["--jobs", "1"];
        all.extend_from_slice(args);
        let output = self.run(&all);
        render(self.path(), &output)
    }
}

/// `status`, `stdout` and `stderr` of a command, with temp paths, digests and times replaced.
pub fn render(root: &Path, output: &Output) -> String {
    let text = format!(
        "status: {}\n--- stdout\n{}--- stderr\n{}",
        output
            .status
            .code()
            .map_or("signal".to_string(), |c| c.to_string()),
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    filter(root, &text)
}

pub fn filter(root: &Path, text: &str) -> String {
    let mut text = text.replace(&root.display().to_string(), "[TEMP]");
    // How a source entered the store depends on the temp folder's file system (reflink or
    // copy): `show` prints it, tests/source_mode.rs checks it.
    text = text
        .split('\n')
        .map(|line| {
            if line.starts_with("  stored   ") {
                "  stored   [HOW]"
            } else {
                line
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    if let Ok(canonical) = std::fs::canonicalize(root) {
        text = text.replace(&canonical.display().to_string(), "[TEMP]");
    }
    let mut out = String::new();
    let mut rest = text.as_str();
    // Hex runs of 64 and 12 digits (keys, digests, short digests).
    while let Some((start, len)) = find_hex(rest) {
        out.push_str(&rest[..start]);
        out.push_str(match len {
            64 => "[HASH]",
            62 => "[OBJECT]",
            _ => "[SHORT]",
        });
        rest = &rest[start + len..];
    }
    out.push_str(rest);
    filter_times(&out)
}

/// The first maximal run of lowercase hex digits that is 64 long, or 12 long with a letter.
fn find_hex(text: &str) -> Option<(usize, usize)> {
    let bytes = text.as_bytes();
    let is_hex = |b: u8| b.is_ascii_digit() || (b'a'..=b'f').contains(&b);
    let mut i = 0;
    while i < bytes.len() {
        if !is_hex(bytes[i]) || (i > 0 && bytes[i - 1].is_ascii_alphanumeric()) {
            i += 1;
            continue;
        }
        let mut j = i;
        while j < bytes.len() && is_hex(bytes[j]) {
            j += 1;
        }
        let boundary = j == bytes.len() || !bytes[j].is_ascii_alphanumeric();
        let len = j - i;
        let has_letter = bytes[i..j].iter().any(u8::is_ascii_alphabetic);
        if boundary && (len == 64 || len == 62 || (len == 12 && has_letter)) {
            return Some((i, len));
        }
        i = j;
    }
    None
}

/// `0.01 s`, `12.3 s`, `2 min 05 s` → `[TIME]`.
fn filter_times(text: &str) -> String {
    let mut out = String::new();
    for line in text.split_inclusive('\n') {
        // What the exec sandbox enforces depends on the kernel's Landlock ABI.
        if let Some(at) = line.find("sandbox: Landlock ABI ") {
            out.push_str(&line[..at]);
            out.push_str("sandbox: Landlock ABI [N]: [RULES]");
            if line.ends_with('\n') {
                out.push('\n');
            }
            continue;
        }
        let mut words: Vec<String> = Vec::new();
        let tokens: Vec<&str> = line.split(' ').collect();
        let mut i = 0;
        while i < tokens.len() {
            let token = tokens[i].trim_start_matches('(');
            let next = tokens.get(i + 1).map(|t| t.trim_end_matches(['\n', ')']));
            if token.parse::<f64>().is_ok() && next == Some("s") {
                let open = if tokens[i].starts_with('(') { "(" } else { "" };
                let close = tokens[i + 1].trim_start_matches('s');
                words.push(format!("{open}[TIME]{close}"));
                i += 2;
                continue;
            }
            words.push(tokens[i].to_string());
            i += 1;
        }
        out.push_str(&words.join(" "));
    }
    out
}

/// A recipe counting the words of `data.txt` with `wc`, through `exec`.
pub const COUNT_RECIPE: &str = r#"description = "Counts the words of a file"
[params]
file = "../data.txt"
factor = 2

[node.data]
op = "source"
path = "${file}"

[node.count]
op = "exec"
in = { text = "data.out" }
argv = ["sh", "-c", "printf '{\"value\": %d, \"factor\": ${factor}}' $(wc -w < {in.text}) > {out.result}"]
outputs = { result = "result.json" }
"#;

/// A table over [`COUNT_RECIPE`].
pub const WORDS_TABLE: &str = r#"title = "Words"
columns = { factor = [1, 2] }
cell = "count.result"
format = { value = "{value}", mean = true, delta_vs = "base" }

[[row]]
label = "base"
recipe = "../recipes/count.toml"

[[row]]
label = "other"
recipe = "../recipes/count.toml"
set = { file = "../other.txt" }
"#;

/// A project with the count recipe, the words table and two data files.
pub fn words_project() -> Project {
    let project = Project::new();
    project
        .write("data.txt", "one two three four five six\n")
        .write("other.txt", "alpha beta gamma\n")
        .write("recipes/count.toml", COUNT_RECIPE)
        .write("tables/words.toml", WORDS_TABLE);
    project
}
