//! Tidy checks of the source tree: what ARCHITECTURE.md says about `unsafe`
//! stays true.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Every `.rs` file under `dir`, relative to the crate root, `/`-separated.
fn rust_files(dir: &Path, out: &mut Vec<String>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.expect("directory entry").path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            let rel = p.strip_prefix(root()).expect("under the crate root");
            out.push(rel.to_string_lossy().replace('\\', "/"));
        }
    }
}

/// The line without its `//` comment (a `//` inside a string cuts it short,
/// which can only hide a keyword, never invent one).
fn code(line: &str) -> &str {
    line.find("//").map_or(line, |i| &line[..i])
}

/// Whether `text` has the keyword `unsafe` (not `unsafe_code`).
fn has_unsafe(text: &str) -> bool {
    let word = |c: char| c.is_alphanumeric() || c == '_';
    text.match_indices("unsafe").any(|(i, _)| {
        let before = text[..i].chars().next_back();
        let after = text[i + "unsafe".len()..].chars().next();
        !before.is_some_and(word) && !after.is_some_and(word)
    })
}

/// The files ARCHITECTURE.md lists under "Unsafe code only in these files".
fn listed_files() -> BTreeSet<String> {
    let arch = std::fs::read_to_string(root().join("ARCHITECTURE.md")).expect("ARCHITECTURE.md");
    let mut lines = arch
        .lines()
        .skip_while(|l| !l.starts_with("- **Unsafe code"));
    assert!(
        lines.next().is_some(),
        "ARCHITECTURE.md has no \"- **Unsafe code\" invariant"
    );
    lines
        .take_while(|l| l.starts_with("  "))
        .filter_map(|l| l.strip_prefix("  - `"))
        .map(|l| l.split('`').next().expect("a path").to_string())
        .collect()
}

#[test]
fn unsafe_is_only_in_the_files_architecture_lists() {
    let mut files = Vec::new();
    rust_files(&root().join("src"), &mut files);
    let with_unsafe: BTreeSet<String> = files
        .iter()
        .filter(|f| {
            let text = std::fs::read_to_string(root().join(f)).expect("source file");
            text.lines().any(|l| has_unsafe(code(l)))
        })
        .cloned()
        .collect();
    let listed = listed_files();
    let unlisted: Vec<_> = with_unsafe.difference(&listed).collect();
    let stale: Vec<_> = listed.difference(&with_unsafe).collect();
    assert!(
        unlisted.is_empty(),
        "unsafe in files ARCHITECTURE.md (Invariants) does not list: {unlisted:?}"
    );
    assert!(
        stale.is_empty(),
        "ARCHITECTURE.md (Invariants) lists files without unsafe: {stale:?}"
    );
}

/// Whether line `i` says `SAFETY`, or the comment above it does (the
/// `//` lines right above, skipping attributes such as the lint's allow).
fn has_safety_comment(lines: &[&str], i: usize) -> bool {
    let above = lines[..i]
        .iter()
        .rev()
        .map(|l| l.trim_start())
        .skip_while(|l| l.starts_with("#["))
        .take_while(|l| l.starts_with("//"));
    lines[i].contains("SAFETY") || above.into_iter().any(|l| l.contains("SAFETY"))
}

#[test]
fn every_unsafe_site_has_a_safety_comment_above_it() {
    let mut files = Vec::new();
    rust_files(&root().join("src"), &mut files);
    let mut missing = Vec::new();
    for f in &files {
        let text = std::fs::read_to_string(root().join(f)).expect("source file");
        let lines: Vec<&str> = text.lines().collect();
        for (i, l) in lines.iter().enumerate() {
            if has_unsafe(code(l)) && !has_safety_comment(&lines, i) {
                missing.push(format!("{f}:{}", i + 1));
            }
        }
    }
    assert!(
        missing.is_empty(),
        "unsafe without a `// SAFETY:` comment right above it: {missing:?}"
    );
}

#[test]
fn the_checks_see_what_they_look_for() {
    assert!(has_unsafe("    unsafe {"));
    assert!(has_unsafe("let m = unsafe { map(f) };"));
    assert!(has_unsafe("unsafe impl Sync for T {}"));
    assert!(!has_unsafe("#[allow(unsafe_code)]"));
    assert!(!has_unsafe(code("x // unsafe in a comment")));
    let site = ["// SAFETY: why", "#[allow(unsafe_code)]", "unsafe {"];
    assert!(has_safety_comment(&site, 2));
    let bare = [
        "// Why, without the word.",
        "#[allow(unsafe_code)]",
        "unsafe {",
    ];
    assert!(!has_safety_comment(&bare, 2));
    assert!(listed_files().contains("src/store/mapped.rs"));
}
