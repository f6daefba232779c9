//! The library's modules follow the data, and no module imports one above it:
//! `hash` / `fsio` → `log` (with `robot`) → `vti` → `geometry` / `truth` → `labels` /
//! `robot_draft` → `features` → `bank` → `predict` → `pipeline` → `agent` / `eval` / `viz` →
//! `study`, with `sim` (which only writes drives) beside `study`: only the CLI and the studies
//! call it. A module may name only modules of a lower rank in [`RANKS`] (and the pairs of
//! [`ALSO_ALLOWED`]).
//!
//! Nothing imports the crate root (src/lib.rs) but the binary (src/main.rs, src/cli/): a
//! `crate::NAME` whose NAME is not a top-level module is an error. And only `log` (which
//! defines it) and the one drive loop, `pipeline::drive`, call `.next_event(`.
//!
//! Checked from the source by a small tokenizer (comments, strings and char literals
//! stripped): every `crate::` path, in `use` trees or in code, and every `super::` chain that
//! climbs to the crate root, resolved from the file's place under src/ and its inline `mod`s.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Rank of each top-level module: a module may import only lower ranks. A module listed here
/// need not exist yet; one that exists must be listed.
const RANKS: &[(&str, u32)] = &[
    ("hash", 0),
    ("fsio", 0),
    ("robot", 0),
    ("log", 1),
    ("vti", 2),
    ("geometry", 3),
    ("truth", 3),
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
    ("sim", 10),
    ("ros", 10),
];

/// `(importer, imported)` pairs of the same rank that are allowed anyway: the studies run the
/// simulator.
const ALSO_ALLOWED: &[(&str, &str)] = &[("study", "sim")];

/// Whether a file of `module` may call `.next_event(`: `log`'s files (which define it) and the
/// one drive loop, `pipeline::drive`.
fn may_walk_drives(module: &[String]) -> bool {
    module.first().is_some_and(|m| m == "log") || *module == ["pipeline", "drive"]
}

// ---------------------------------------------------------------------------------------------
// The tokenizer

/// A token of Rust source: comments and whitespace are gone, literals blanked.
#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Ident(String),
    /// `::`
    PathSep,
    Punct(char),
    /// A string, char or number literal (its text is dropped).
    Literal,
    Lifetime,
}

#[derive(Debug, Clone)]
struct Token {
    tok: Tok,
    line: usize,
}

fn is_ident_start(c: char) -> bool {
    c == '_' || c.is_alphabetic()
}

fn is_ident_char(c: char) -> bool {
    c == '_' || c.is_alphanumeric()
}

/// Skips a `"…"` or `'…'` literal whose opening quote is at `i`; returns the index after it.
fn skip_quoted(s: &[char], mut i: usize, line: &mut usize) -> usize {
    let quote = s[i];
    i += 1;
    while i < s.len() {
        match s[i] {
            '\\' => {
                if s.get(i + 1) == Some(&'\n') {
                    *line += 1;
                }
                i += 2;
            }
            '\n' => {
                *line += 1;
                i += 1;
            }
            c if c == quote => return i + 1,
            _ => i += 1,
        }
    }
    i
}

/// The number of `#` of a raw string `r#…#"` whose `r` is at `i`, or `None` if none starts
/// there.
fn raw_string_hashes(s: &[char], i: usize) -> Option<usize> {
    if s.get(i) != Some(&'r') {
        return None;
    }
    let hashes = s[i + 1..].iter().take_while(|&&c| c == '#').count();
    (s.get(i + 1 + hashes) == Some(&'"')).then_some(hashes)
}

/// Skips a raw string whose `r` is at `i`, with `hashes` `#`; returns the index after it.
fn skip_raw(s: &[char], i: usize, hashes: usize, line: &mut usize) -> usize {
    let mut k = i + 2 + hashes;
    while k < s.len() {
        if s[k] == '\n' {
            *line += 1;
        } else if s[k] == '"'
            && s[k + 1..]
                .iter()
                .take(hashes)
                .filter(|&&c| c == '#')
                .count()
                == hashes
        {
            return k + 1 + hashes;
        }
        k += 1;
    }
    k
}

/// Skips a block comment (nested ones too) that opens at `i`; returns the index after it.
fn skip_block_comment(s: &[char], mut i: usize, line: &mut usize) -> usize {
    let mut depth = 0;
    while i < s.len() {
        if s[i] == '/' && s.get(i + 1) == Some(&'*') {
            depth += 1;
            i += 2;
        } else if s[i] == '*' && s.get(i + 1) == Some(&'/') {
            depth -= 1;
            i += 2;
            if depth == 0 {
                return i;
            }
        } else {
            if s[i] == '\n' {
                *line += 1;
            }
            i += 1;
        }
    }
    i
}

/// The tokens of `text`, each with its line (from 1).
fn tokens(text: &str) -> Vec<Token> {
    let s: Vec<char> = text.chars().collect();
    let mut out = Vec::new();
    let mut line = 1;
    let mut i = 0;
    while i < s.len() {
        let c = s[i];
        let next = s.get(i + 1).copied();
        let start_line = line;
        let tok = if c == '\n' {
            line += 1;
            i += 1;
            None
        } else if c.is_whitespace() {
            i += 1;
            None
        } else if c == '/' && next == Some('/') {
            while i < s.len() && s[i] != '\n' {
                i += 1;
            }
            None
        } else if c == '/' && next == Some('*') {
            i = skip_block_comment(&s, i, &mut line);
            None
        } else if c == '"' {
            i = skip_quoted(&s, i, &mut line);
            Some(Tok::Literal)
        } else if c == '\'' {
            if next == Some('\\') || s.get(i + 2) == Some(&'\'') {
                i = skip_quoted(&s, i, &mut line);
                Some(Tok::Literal)
            } else {
                // a lifetime or a loop label: `'a`, `'static`
                i += 1;
                while i < s.len() && is_ident_char(s[i]) {
                    i += 1;
                }
                Some(Tok::Lifetime)
            }
        } else if is_ident_start(c) {
            // literal prefixes: r"…", r#"…"#, b"…", br"…", b'…', c"…", cr"…"; raw idents r#x
            let raw_at = if c == 'b' || c == 'c' { i + 1 } else { i };
            if let Some(hashes) = raw_string_hashes(&s, raw_at) {
                i = skip_raw(&s, raw_at, hashes, &mut line);
                Some(Tok::Literal)
            } else if (c == 'b' || c == 'c') && next == Some('"') || c == 'b' && next == Some('\'')
            {
                i = skip_quoted(&s, i + 1, &mut line);
                Some(Tok::Literal)
            } else {
                if c == 'r' && next == Some('#') && s.get(i + 2).is_some_and(|&c| is_ident_start(c))
                {
                    i += 2;
                }
                let start = i;
                while i < s.len() && is_ident_char(s[i]) {
                    i += 1;
                }
                Some(Tok::Ident(s[start..i].iter().collect()))
            }
        } else if c.is_ascii_digit() {
            while i < s.len()
                && (is_ident_char(s[i])
                    || s[i] == '.' && s.get(i + 1).is_some_and(|c| c.is_ascii_digit()))
            {
                i += 1;
            }
            Some(Tok::Literal)
        } else if c == ':' && next == Some(':') {
            i += 2;
            Some(Tok::PathSep)
        } else {
            i += 1;
            Some(Tok::Punct(c))
        };
        if let Some(tok) = tok {
            out.push(Token {
                tok,
                line: start_line,
            });
        }
    }
    out
}

fn is_ident(t: Option<&Token>, name: &str) -> bool {
    matches!(t, Some(Token { tok: Tok::Ident(n), .. }) if n == name)
}

fn is_tok(t: Option<&Token>, tok: &Tok) -> bool {
    t.is_some_and(|t| t.tok == *tok)
}

// ---------------------------------------------------------------------------------------------
// Paths

/// The first segments of the use tree (or path) starting at `toks[i]`: one name, `*`, or the
/// first segment of each tree of a `{…}` group, nested groups included.
fn heads(toks: &[Token], i: usize) -> Vec<(usize, String)> {
    let Some(t) = toks.get(i) else {
        return Vec::new();
    };
    match &t.tok {
        Tok::Ident(name) => vec![(t.line, name.clone())],
        Tok::Punct('*') => vec![(t.line, "*".to_string())],
        Tok::Punct('{') => {
            let mut out = Vec::new();
            let mut depth = 0;
            let mut tree_start = true;
            for (k, t) in toks.iter().enumerate().skip(i + 1) {
                match t.tok {
                    Tok::Punct('}') if depth == 0 => break,
                    Tok::Punct(',') if depth == 0 => {
                        tree_start = true;
                        continue;
                    }
                    _ => {}
                }
                if depth == 0 && tree_start {
                    out.extend(heads(toks, k));
                    tree_start = false;
                }
                match t.tok {
                    Tok::Punct('{') => depth += 1,
                    Tok::Punct('}') => depth -= 1,
                    _ => {}
                }
            }
            out
        }
        _ => Vec::new(),
    }
}

/// What a file's paths take from the crate root: `(line, NAME)` for each `crate::NAME` and each
/// `super::…::NAME` that climbs to the root, where `module` is the file's module path (empty
/// for the crate root). NAME is `*` for a glob of the root and `super` for a chain that climbs
/// above it.
fn root_names(text: &str, module: &[String]) -> Vec<(usize, String)> {
    let toks = tokens(text);
    let mut out = Vec::new();
    let mut depth = 0usize;
    // the depth inside each inline `mod NAME {…}` around the current token
    let mut inline: Vec<usize> = Vec::new();
    for (i, t) in toks.iter().enumerate() {
        let prev = |k: usize| i.checked_sub(k).map(|j| &toks[j]);
        match &t.tok {
            Tok::Punct('{') => depth += 1,
            Tok::Punct('}') => {
                if inline.last() == Some(&depth) {
                    inline.pop();
                }
                depth = depth.saturating_sub(1);
            }
            Tok::Ident(kw)
                if kw == "mod"
                    && matches!(toks.get(i + 1).map(|t| &t.tok), Some(Tok::Ident(_)))
                    && is_tok(toks.get(i + 2), &Tok::Punct('{')) =>
            {
                inline.push(depth + 1);
            }
            Tok::Ident(kw)
                if kw == "crate"
                    && !is_tok(prev(1), &Tok::PathSep)
                    && is_tok(toks.get(i + 1), &Tok::PathSep) =>
            {
                out.extend(heads(&toks, i + 2));
            }
            Tok::Ident(kw) if kw == "super" => {
                // a chain starts here unless a path runs into it (`self::super` is a start)
                let starts = !is_tok(prev(1), &Tok::PathSep)
                    || is_ident(prev(2), "self") && !is_tok(prev(3), &Tok::PathSep);
                if !starts {
                    continue;
                }
                let mut ups = 0;
                let mut k = i;
                let mut tail = None;
                while is_ident(toks.get(k), "super") {
                    ups += 1;
                    if !is_tok(toks.get(k + 1), &Tok::PathSep) {
                        break; // `pub(super)`, `pub(in super::super)`: no name follows
                    }
                    k += 2;
                    if !is_ident(toks.get(k), "super") {
                        tail = Some(k);
                    }
                }
                let level = module.len() + inline.len();
                if ups > level {
                    out.push((t.line, "super".to_string()));
                } else if let (true, Some(k)) = (ups == level, tail) {
                    out.extend(heads(&toks, k));
                }
            }
            _ => {}
        }
    }
    out
}

/// The lines of a file's `.next_event(` calls (and `Type::next_event(` ones), in code.
fn next_event_calls(text: &str) -> Vec<usize> {
    let toks = tokens(text);
    toks.windows(3)
        .filter(|w| {
            matches!(w[0].tok, Tok::Punct('.') | Tok::PathSep)
                && is_ident(Some(&w[1]), "next_event")
                && matches!(w[2].tok, Tok::Punct('(') | Tok::PathSep)
        })
        .map(|w| w[1].line)
        .collect()
}

// ---------------------------------------------------------------------------------------------
// The source tree

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The module path of a file under src/ (`a/b.rs` and `a/b/mod.rs` are `a::b`, `lib.rs` is
/// the crate root, empty), or `None` for the binary's files (`main.rs`, `cli/`).
fn module_of(rel: &Path) -> Option<Vec<String>> {
    let mut parts: Vec<String> = rel
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    if parts.first().is_some_and(|p| p == "main.rs" || p == "cli") {
        return None;
    }
    if let Some(last) = parts.last_mut() {
        *last = last.trim_end_matches(".rs").to_string();
    }
    if parts.last().is_some_and(|p| p == "mod") || parts == ["lib"] {
        parts.pop();
    }
    Some(parts)
}

/// Every `.rs` file under src/.
struct Source {
    src: PathBuf,
    files: Vec<PathBuf>,
}

impl Source {
    fn read() -> Self {
        let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
        let mut files = Vec::new();
        rust_files(&src, &mut files);
        files.sort();
        Source { src, files }
    }

    fn rel<'a>(&self, f: &'a Path) -> &'a Path {
        f.strip_prefix(&self.src).unwrap()
    }
}

/// What is wrong with what a library file in `module` names from the crate root, where
/// `modules` are the top-level modules there are.
fn import_errors(
    rel: &str,
    module: &[String],
    text: &str,
    modules: &BTreeSet<String>,
) -> Vec<String> {
    let ranks: BTreeMap<&str, u32> = RANKS.iter().copied().collect();
    let Some(top) = module.first() else {
        return Vec::new(); // the crate root may use everything
    };
    let Some(&rank) = ranks.get(top.as_str()) else {
        return Vec::new(); // reported as missing from RANKS
    };
    let mut wrong = Vec::new();
    for (line, name) in root_names(text, module) {
        if name == *top || ALSO_ALLOWED.contains(&(top.as_str(), name.as_str())) {
            continue;
        }
        match ranks.get(name.as_str()) {
            Some(&r) if r < rank => {}
            Some(&r) => wrong.push(format!(
                "src/{rel}:{line} (rank {rank}) imports crate::{name} (rank {r})"
            )),
            None if modules.contains(&name) => {} // reported as missing from RANKS
            None if name == "super" => wrong.push(format!(
                "src/{rel}:{line} has a super:: chain that climbs above the crate root"
            )),
            None => wrong.push(format!(
                "src/{rel}:{line} names crate::{name}, an item of the crate root: move it into \
                 the module that owns it"
            )),
        }
    }
    wrong
}

#[test]
fn no_module_imports_one_above_it() {
    let source = Source::read();
    let library: Vec<(&PathBuf, Vec<String>)> = source
        .files
        .iter()
        .filter_map(|f| Some((f, module_of(source.rel(f))?)))
        .collect();
    let modules: BTreeSet<String> = library
        .iter()
        .filter_map(|(_, m)| m.first().cloned())
        .collect();
    let mut wrong: Vec<String> = modules
        .iter()
        .filter(|m| !RANKS.iter().any(|(r, _)| r == m))
        .map(|m| format!("src/{m} is not in RANKS: give the new module its place in the data flow"))
        .collect();
    for (f, module) in &library {
        let text = std::fs::read_to_string(f).unwrap();
        let rel = source.rel(f).display().to_string();
        wrong.extend(import_errors(&rel, module, &text, &modules));
    }
    assert!(
        wrong.is_empty(),
        "imports against the data flow:\n{}",
        wrong.join("\n")
    );
}

#[test]
fn no_module_walks_a_drive_but_the_drive_loop() {
    let source = Source::read();
    let mut wrong = Vec::new();
    for f in &source.files {
        let rel = source.rel(f);
        let module = module_of(rel).unwrap_or_default();
        if may_walk_drives(&module) {
            continue;
        }
        let text = std::fs::read_to_string(f).unwrap();
        for line in next_event_calls(&text) {
            wrong.push(format!(
                "src/{}:{line} walks a drive's events by hand: implement a \
                 `pipeline::drive::Sink` and run it through `pipeline::drive::run`",
                rel.display()
            ));
        }
    }
    assert!(
        wrong.is_empty(),
        "drive loops by hand:\n{}",
        wrong.join("\n")
    );
}

// ---------------------------------------------------------------------------------------------
// The checker's own tests

fn module(path: &str) -> Vec<String> {
    path.split("::")
        .filter(|s| !s.is_empty())
        .map(str::to_string)
        .collect()
}

fn names(text: &str, path: &str) -> Vec<String> {
    root_names(text, &module(path))
        .into_iter()
        .map(|(_, n)| n)
        .collect()
}

#[test]
fn the_checker_sees_paths_and_groups() {
    let text = "use crate::bank::Bank;\nuse crate::{log, vti::Side};\n// crate::agent in a comment\nlet x = crate::predict::fusion::x();";
    assert_eq!(names(text, "study"), ["bank", "log", "vti", "predict"]);
}

#[test]
fn the_checker_reads_multi_line_nested_groups() {
    let text = "use crate::{\n    log::{self, LogEvent},\n    vti::{Side as S, triple::*},\n    \
                {geometry, labels as l},\n    bank,\n};\nuse crate::{a::{b, c}, d};\nuse crate::*;\n\
                let e = crate::log::LogEvent::Image(..);";
    assert_eq!(
        names(text, "study"),
        ["log", "vti", "geometry", "labels", "bank", "a", "d", "*", "log"]
    );
    let lines: Vec<usize> = root_names(text, &module("study"))
        .iter()
        .map(|(l, _)| *l)
        .collect();
    assert_eq!(lines, [2, 3, 4, 4, 5, 7, 7, 8, 9]);
}

#[test]
fn the_checker_skips_comments_and_strings() {
    let text = "let s = \"crate::agent \\\" crate::viz\"; // crate::eval\n\
                /* crate::eval /* nested crate::eval */ still crate::eval */\n\
                /// crate::study\n//! crate::study\n/** crate::study */\n\
                let c = '\"'; let q = '\\''; let b = b\"crate::viz\"; let bc = b'\"';\n\
                let x = crate::log::f();";
    assert_eq!(names(text, "pipeline"), ["log"]);
    assert_eq!(root_names(text, &module("pipeline"))[0].0, 7);
}

#[test]
fn the_checker_skips_raw_strings() {
    let text = "let s = r#\"a \"quoted\" crate::agent\"#; let t = r\"crate::viz\";\n\
                let u = br##\"crate::eval \"# still\"##; let v = r#type;\nlet x = crate::hash::h();";
    assert_eq!(names(text, "log"), ["hash"]);
}

#[test]
fn the_checker_tells_lifetimes_from_chars() {
    let text = "fn f<'a>(x: &'a crate::log::Drive, c: char) -> &'a crate::vti::Side {\n\
                'outer: loop { if c == 'x' { break 'outer; } }\n    &crate::geometry::S\n}\n\
                impl<'a> crate::labels::T<'a> for X {}";
    assert_eq!(names(text, "study"), ["log", "vti", "geometry", "labels"]);
}

#[test]
fn the_checker_resolves_super_chains() {
    // from a nested module, up to the root
    assert_eq!(names("use super::super::x;", "a::b"), ["x"]);
    assert_eq!(names("mod tests { use super::super::x; }", "hash"), ["x"]);
    assert_eq!(names("use super::super::{x, y::z};", "a::b"), ["x", "y"]);
    // within the module: nothing from the root
    assert!(names("use super::super::params::P;", "features::extract::tests").is_empty());
    assert!(names(
        "pub(super) fn f() {} pub(in super::super) fn g() {}",
        "a::b"
    )
    .is_empty());
    // `use super::*` in `mod tests` is the file's own module; outside it, the root
    let text = "#[cfg(test)]\nmod tests {\n    use super::*;\n    fn f() { let s = \"}\"; }\n}\n\
                use super::*;\nmod inner;\nfn g() { self::super::h(); }";
    assert_eq!(names(text, "hash"), ["*", "h"]);
    assert_eq!(names("use super::x;", "hash"), ["x"]);
    assert_eq!(names("use super::super::x;", "hash"), ["super"]);
}

#[test]
fn the_checker_reports_root_items_and_ranks() {
    let modules: BTreeSet<String> = ["log", "pipeline", "study", "sim", "eval"]
        .map(String::from)
        .into();
    let errors = |text: &str, path: &str| import_errors("f.rs", &module(path), text, &modules);
    assert_eq!(
        errors("use crate::Error;\nuse crate::log::X;", "pipeline"),
        ["src/f.rs:1 names crate::Error, an item of the crate root: move it into the module that owns it"]
    );
    assert_eq!(
        errors("mod tests { use super::super::study; }", "pipeline"),
        ["src/f.rs:1 (rank 8) imports crate::study (rank 10)"]
    );
    assert_eq!(
        errors("use crate::sim::x;", "eval"),
        ["src/f.rs:1 (rank 9) imports crate::sim (rank 10)"]
    );
    assert!(errors("use crate::sim::x; use crate::pipeline;", "study").is_empty());
    assert!(errors("mod tests { use super::*; }", "log").is_empty());
    assert!(errors("use crate::atomic_write;", "").is_empty());
}

#[test]
fn the_checker_sees_next_event_calls_in_code_only() {
    let text = "// drive.next_event()\nlet s = \".next_event(\";\nfn next_event(&mut self) {}\n\
                while let Some(e) = drive.next_event()? {}\nlet e = Source::next_event(&mut d);";
    assert_eq!(next_event_calls(text), [4, 5]);
}

#[test]
fn the_tokenizer_balances_every_source_file() {
    // a literal or comment read wrong would show as unbalanced brackets
    let source = Source::read();
    for f in &source.files {
        let text = std::fs::read_to_string(f).unwrap();
        let mut depth = BTreeMap::new();
        for t in tokens(&text) {
            if let Tok::Punct(c) = t.tok {
                let (open, step) = match c {
                    '{' | '(' | '[' => (c, 1),
                    '}' => ('{', -1),
                    ')' => ('(', -1),
                    ']' => ('[', -1),
                    _ => continue,
                };
                *depth.entry(open).or_insert(0i64) += step;
            }
        }
        assert!(
            depth.values().all(|&d| d == 0),
            "src/{}: brackets {depth:?}",
            source.rel(f).display()
        );
    }
}

/// Every import names what it takes, so a definition can be found from its import: no glob
/// `use` at a file's top level (test files and `mod tests` blocks may take their parent's
/// items with `use super::*`; `std::arch` intrinsics and crates' preludes are globbed as their
/// crates intend).
#[test]
fn imports_are_explicit() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    let mut wrong = Vec::new();
    for f in &files {
        let name = f.file_name().unwrap().to_string_lossy();
        if name == "tests.rs" || name.ends_with("_tests.rs") {
            continue;
        }
        let text = std::fs::read_to_string(f).unwrap();
        for (i, line) in text.lines().enumerate() {
            let glob = (line.starts_with("use ") || line.starts_with("pub use "))
                && line.trim_end().ends_with("::*;");
            let allowed = line.contains("std::arch::") || line.contains("::prelude::");
            if glob && !allowed {
                wrong.push(format!(
                    "{}:{}: `{}`: name the items",
                    f.strip_prefix(&src).unwrap().display(),
                    i + 1,
                    line.trim()
                ));
            }
        }
    }
    assert!(wrong.is_empty(), "glob imports:\n{}", wrong.join("\n"));
}
