//! The library's modules follow the data, and no module imports one above it:
//! `log → vti → geometry → labels → features → bank → predict → pipeline → agent / eval / viz
//! → study`, with `robot` (the robot file) under `log`, `sim` (which only writes drives, with
//! the VTI triple of its truth) beside `geometry`, and `robot_draft` beside `labels`. Checked
//! from the source: every `crate::MODULE` path in a module's files must name a module of a
//! lower rank (or the crate root's `atomic_write`, `atomic_write_with` and `Error`).

use std::collections::BTreeMap;
use std::path::Path;

/// Rank of each top-level module: a module may import only lower ranks.
const RANKS: &[(&str, u32)] = &[
    ("hash", 0),
    ("robot", 0),
    ("log", 1),
    ("vti", 2),
    ("sim", 3),
    ("geometry", 3),
    ("labels", 4),
    ("robot_draft", 4),
    ("features", 5),
    ("bank", 6),
    ("predict", 7),
    ("pipeline", 8),
    ("agent", 9),
    ("eval", 9),
    ("viz", 9),
    ("study", 10),
];

/// Names at the crate root that any module may use.
const ROOT_ITEMS: &[&str] = &["atomic_write", "atomic_write_with", "Error"];

fn rust_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The `crate::NAME` paths a file names, outside comments.
fn crate_paths(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    for line in text.lines() {
        let code = line.split("//").next().unwrap_or("");
        let mut rest = code;
        while let Some(i) = rest.find("crate::") {
            let tail = &rest[i + "crate::".len()..];
            let name: String = tail
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect();
            if !name.is_empty() {
                out.push(name);
            }
            rest = tail;
        }
        // `use crate::{a, b}` groups
        if let Some(i) = code.find("crate::{") {
            let group = &code[i + "crate::{".len()..];
            for part in group.split(['{', '}', ',']) {
                let name: String = part
                    .trim()
                    .chars()
                    .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                    .collect();
                if !name.is_empty() {
                    out.push(name);
                }
            }
        }
    }
    out
}

#[test]
fn no_module_imports_one_above_it() {
    let ranks: BTreeMap<&str, u32> = RANKS.iter().copied().collect();
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    let mut wrong = Vec::new();
    let mut seen_modules = std::collections::BTreeSet::new();
    for f in &files {
        let rel = f.strip_prefix(&src).unwrap();
        let top = rel
            .components()
            .next()
            .unwrap()
            .as_os_str()
            .to_string_lossy()
            .trim_end_matches(".rs")
            .to_string();
        if top == "lib" || top == "main" || top == "cli" {
            continue; // the crate root and the binary may use everything
        }
        let Some(&rank) = ranks.get(top.as_str()) else {
            panic!("src/{top} is not in RANKS: give the new module its place in the data flow");
        };
        seen_modules.insert(top.clone());
        let text = std::fs::read_to_string(f).unwrap();
        for name in crate_paths(&text) {
            if name == top || ROOT_ITEMS.contains(&name.as_str()) {
                continue;
            }
            match ranks.get(name.as_str()) {
                Some(&r) if r < rank => {}
                Some(&r) => wrong.push(format!(
                    "{} (rank {rank}) imports crate::{name} (rank {r})",
                    rel.display()
                )),
                None => wrong.push(format!(
                    "{} names crate::{name}, not a module",
                    rel.display()
                )),
            }
        }
    }
    assert!(
        wrong.is_empty(),
        "imports against the data flow:\n{}",
        wrong.join("\n")
    );
    // the table names every module there is, and nothing else
    let listed: std::collections::BTreeSet<String> =
        RANKS.iter().map(|(m, _)| m.to_string()).collect();
    assert_eq!(seen_modules, listed);
}

#[test]
fn the_checker_sees_paths_and_groups() {
    let text = "use crate::bank::Bank;\nuse crate::{log, vti::Side};\n// crate::agent in a comment\nlet x = crate::predict::fusion::x();";
    assert_eq!(crate_paths(text), ["bank", "log", "vti", "predict"]);
}
