//! The module list in `src/lib.rs` is the order data flows through a solve,
//! and each module may use only the modules listed above it: reading the
//! list top to bottom reads the algorithm, and nothing low-level reaches up
//! into the solver. Tests (`#[cfg(test)]` and below, and `tests.rs` files)
//! may use anything.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

/// `mod name;` lines of lib.rs, in order.
fn modules() -> Vec<String> {
    let lib = std::fs::read_to_string(src().join("lib.rs")).unwrap();
    lib.lines()
        .map(str::trim)
        .filter_map(|l| {
            let l = l.strip_prefix("pub ").unwrap_or(l);
            let name = l.strip_prefix("mod ")?.strip_suffix(';')?;
            Some(name.to_string())
        })
        .collect()
}

/// The source files of module `name`: name.rs, or name/ recursively.
fn files(name: &str) -> Vec<PathBuf> {
    let file = src().join(format!("{name}.rs"));
    if file.exists() {
        return vec![file];
    }
    let mut out = Vec::new();
    let mut stack = vec![src().join(name)];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "rs") {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// The items lib.rs re-exports (`pub use module::{A, b as c};`), each with
/// the module it comes from: `crate::Problem` is a use of `problem`.
fn reexports() -> HashMap<String, String> {
    let lib = std::fs::read_to_string(src().join("lib.rs")).unwrap();
    let mut out = HashMap::new();
    let mut rest = lib.as_str();
    while let Some(i) = rest.find("\npub use ") {
        rest = &rest[i + "\npub use ".len()..];
        let end = rest.find(';').unwrap();
        let (stmt, tail) = (&rest[..end], &rest[end..]);
        rest = tail;
        let Some((module, items)) = stmt.split_once("::") else {
            continue;
        };
        let items = items.trim().trim_start_matches('{').trim_end_matches('}');
        for item in items.split(',') {
            // `a as b` exports b.
            let name = item.split(" as ").last().unwrap().trim();
            if !name.is_empty() {
                out.insert(name.to_string(), module.trim().to_string());
            }
        }
    }
    out
}

/// The crate modules a file refers to (`crate::x`, or `crate::Item` of an
/// item lib.rs re-exports from module x), outside comments and before its
/// tests (a `tests.rs` is all tests).
fn uses(path: &Path, known: &[String]) -> Vec<String> {
    let exported = reexports();
    let module_of = |name: &str| -> Option<String> {
        if known.iter().any(|k| k == name) {
            Some(name.to_string())
        } else {
            exported.get(name).cloned()
        }
    };
    if path.file_name().is_some_and(|n| n == "tests.rs") {
        return Vec::new();
    }
    let text = std::fs::read_to_string(path).unwrap();
    let mut found = Vec::new();
    for line in text.lines() {
        let l = line.trim();
        if l.starts_with("#[cfg(test)]") {
            break;
        }
        if l.starts_with("//") {
            continue;
        }
        let mut rest = l;
        while let Some(i) = rest.find("crate::") {
            rest = &rest[i + "crate::".len()..];
            let name: String = rest
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_')
                .collect();
            if let Some(m) = module_of(&name).filter(|m| !found.contains(m)) {
                found.push(m);
            }
        }
        // `use crate::{a, b::c}` groups.
        if let Some(group) = l.strip_prefix("use crate::{") {
            for part in group.split(',') {
                let name: String = part
                    .trim()
                    .chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_')
                    .collect();
                if let Some(m) = module_of(&name).filter(|m| !found.contains(m)) {
                    found.push(m);
                }
            }
        }
    }
    found
}

#[test]
fn each_module_uses_only_the_modules_above_it() {
    let order = modules();
    assert!(order.len() > 10, "lib.rs lists {order:?}");
    let position: HashMap<&str, usize> = order
        .iter()
        .enumerate()
        .map(|(i, m)| (m.as_str(), i))
        .collect();
    let mut wrong = Vec::new();
    for (i, m) in order.iter().enumerate() {
        for f in files(m) {
            for u in uses(&f, &order) {
                if position[u.as_str()] > i {
                    wrong.push(format!(
                        "{} (module {m}, #{i}) uses {u} (#{})",
                        f.strip_prefix(src()).unwrap().display(),
                        position[u.as_str()]
                    ));
                }
            }
        }
    }
    assert!(
        wrong.is_empty(),
        "modules that use modules listed below them in lib.rs:\n{}",
        wrong.join("\n")
    );
}

/// The re-exports are read: an import through them is caught like one
/// through the module's path.
#[test]
fn reexports_are_resolved_to_their_modules() {
    let r = reexports();
    assert_eq!(r.get("Problem").map(String::as_str), Some("problem"));
    assert_eq!(r.get("simd_level").map(String::as_str), Some("simd"));
    assert_eq!(r.get("Preconditioner").map(String::as_str), Some("options"));
    assert_eq!(r.get("solve_with_callback").map(String::as_str), Some("lm"));
}

/// An import through a re-export counts as a use of the module behind it:
/// `crate::Summary` in a file is a use of `summary`, `use crate::{Options,
/// Problem}` of `options` and `problem`.
#[test]
fn an_import_through_a_reexport_is_a_use_of_its_module() {
    let dir = std::env::temp_dir().join(format!("lieba-layout-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("probe.rs");
    std::fs::write(
        &file,
        "use crate::{Options, Problem};\nfn f(s: &crate::Summary) {}\n#[cfg(test)]\nuse crate::Covariance;\n",
    )
    .unwrap();
    let mut found = uses(&file, &modules());
    found.sort();
    std::fs::remove_dir_all(&dir).unwrap();
    assert_eq!(found, ["options", "problem", "summary"]);
}
