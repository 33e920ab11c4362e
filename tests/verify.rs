//! `verify`: a clean rebuild reproduces the store and the lock; a non-deterministic node is
//! caught and named; a result that moved away from the lock is reported.

use crate::support::{Project, words_project};

#[test]
fn verify_reproduces_the_store_and_the_lock() {
    let project = words_project();
    project.run(&["run", "tables/words.toml"]);
    insta::assert_snapshot!(
        "verify_update_lock",
        project.snapshot(&[
            "verify",
            "--update-lock",
            "--scale",
            "tiny",
            "tables/words.toml"
        ])
    );
    let lock = std::fs::read_to_string(project.path().join("artifacts/lock.toml")).unwrap();
    assert!(lock.contains("scale = \"tiny\""), "{lock}");
    assert_eq!(lock.matches("[[cell]]").count(), 4);
    insta::assert_snapshot!(
        "verify_ok",
        project.snapshot(&["verify", "tables/words.toml"])
    );
}

#[test]
fn verify_catches_a_non_deterministic_exec_node() {
    let project = Project::new();
    project.write(
        "recipes/random.toml",
        r#"[node.stable]
op = "exec"
argv = ["sh", "-c", "echo '{\"value\": 1}' > {out.result}"]
outputs = { result = "r.json" }

[node.noisy]
op = "exec"
in = { x = "stable.result" }
argv = ["sh", "-c", "od -An -N8 -tx1 /dev/urandom > {out.result}"]
outputs = { result = "r.txt" }

[node.after]
op = "exec"
in = { x = "noisy.result" }
argv = ["cp", "{in.x}", "{out.result}"]
outputs = { result = "r.txt" }
"#,
    );
    project.run(&["run", "recipes/random.toml"]);
    let text = project.snapshot(&["verify", "recipes/random.toml"]);
    assert!(text.starts_with("status: 1\n"), "{text}");
    assert!(
        text.contains("first divergent node: recipes/random.toml › noisy  [exec]"),
        "{text}"
    );
    // The two digests of the random output are 12 hex digits that are all decimal about once in
    // 280 runs, which the shared filter leaves alone (it cannot tell them from numbers): redact
    // this line's digests whatever their digits.
    let text: String = text
        .lines()
        .map(|line| match line.split_once("result: ") {
            Some((indent, _)) => format!("{indent}result: [SHORT] → [SHORT]\n"),
            None => format!("{line}\n"),
        })
        .collect();
    insta::assert_snapshot!("verify_non_deterministic", text);
}

#[test]
fn verify_reports_cells_that_moved_away_from_the_lock() {
    let project = words_project();
    project.run(&[
        "verify",
        "--update-lock",
        "--scale",
        "tiny",
        "tables/words.toml",
    ]);
    project.write("data.txt", "just three words\n");
    let text = project.snapshot(&["verify", "tables/words.toml"]);
    assert!(text.starts_with("status: 1\n"), "{text}");
    insta::assert_snapshot!("verify_lock_mismatch", text);
}
