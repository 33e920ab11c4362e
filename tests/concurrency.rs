//! Two `run`s at once on one store: both succeed with the same table, and no node is
//! computed twice (each exec node appends one line to a counter file when it really runs; the
//! file is outside the nodes' work folders, so they run with `sandbox = "none"`).

use crate::support::Project;

#[test]
fn two_concurrent_runs_compute_each_node_once() {
    let project = Project::new();
    let counter = project.path().join("counter.txt");
    let mut recipe = String::new();
    for i in 0..6 {
        recipe.push_str(&format!(
            "[node.n{i}]\nop = \"exec\"\nsandbox = \"none\"\nargv = [\"sh\", \"-c\", \"echo n{i} >> \\\"$COUNTER\\\"; sleep 0.1; echo '{{\\\"value\\\": {i}}}' > {{out.result}}\"]\nenv = {{ COUNTER = \"{}\" }}\noutputs = {{ result = \"r.json\" }}\n\n",
            counter.display()
        ));
    }
    recipe.push_str("[node.total]\nop = \"exec\"\nin = { a = \"n0.result\", b = \"n5.result\" }\nargv = [\"cp\", \"{in.b}\", \"{out.result}\"]\noutputs = { result = \"r.json\" }\n");
    project.write("recipes/many.toml", &recipe);
    project.write(
        "tables/many.toml",
        "title = \"Many\"\ncell = \"total.result\"\n\n[[row]]\nlabel = \"all\"\nrecipe = \"../recipes/many.toml\"\n",
    );
    let a = project
        .command(&["run", "--quiet", "tables/many.toml"])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let b = project
        .command(&["run", "--quiet", "tables/many.toml"])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let a = a.wait_with_output().unwrap();
    let b = b.wait_with_output().unwrap();
    for run in [&a, &b] {
        assert!(
            run.status.success(),
            "{}",
            String::from_utf8_lossy(&run.stderr)
        );
    }
    let lines = std::fs::read_to_string(&counter).unwrap();
    let mut names: Vec<&str> = lines.lines().collect();
    names.sort();
    assert_eq!(
        names,
        vec!["n0", "n1", "n2", "n3", "n4", "n5"],
        "a node ran twice: {lines}"
    );
}
