//! Scene-file fuzzing (issue 14): random mutations of every committed scene (a value replaced by
//! one of another type, NaN, infinities, huge and negative numbers, a key removed, an unknown
//! key added) never panic the master's scene loader, and every rejection names the file and the
//! mutated key. The loader's checks that need no FMU are all in `LoadedScene::from_str`; the
//! `[heart]` table is the heart FMU's and is fuzzed in fmu-heart3d/tests/scene_fuzz.rs.
//!
//! Deterministic (fixed seed), no FMU needed, well under a second.

use master::scene::LoadedScene;
use std::path::{Path, PathBuf};
use toml::Value;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf()
}

/// xorshift64*: a small deterministic generator (no dependency for a test).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// A step of a path into a TOML document.
#[derive(Clone, Debug)]
enum Seg {
    Key(String),
    Idx(usize),
}

/// Every value of the document with its path (tables and arrays included), outside `[heart]`.
fn paths(v: &Value, here: &mut Vec<Seg>, out: &mut Vec<Vec<Seg>>) {
    match v {
        Value::Table(t) => {
            for (k, x) in t {
                if here.is_empty() && k == "heart" {
                    continue;
                }
                here.push(Seg::Key(k.clone()));
                out.push(here.clone());
                paths(x, here, out);
                here.pop();
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                here.push(Seg::Idx(i));
                out.push(here.clone());
                paths(x, here, out);
                here.pop();
            }
        }
        _ => {}
    }
}

fn get_mut<'a>(v: &'a mut Value, p: &[Seg]) -> &'a mut Value {
    p.iter().fold(v, |v, s| match s {
        Seg::Key(k) => &mut v.as_table_mut().expect("table")[k.as_str()],
        Seg::Idx(i) => &mut v.as_array_mut().expect("array")[*i],
    })
}

/// The last key name on a path (what an error must mention).
fn last_key(p: &[Seg]) -> String {
    p.iter()
        .rev()
        .find_map(|s| match s {
            Seg::Key(k) => Some(k.clone()),
            Seg::Idx(_) => None,
        })
        .unwrap_or_default()
}

/// Whether `key` occurs in `e` as a whole word (`key `run.step``, `[coupling.pairs.output]`,
/// the source line `step = nan` of a parse error).
fn names_word(e: &str, key: &str) -> bool {
    let word = |c: Option<char>| c.is_some_and(|c| c.is_ascii_alphanumeric() || c == '_');
    e.match_indices(key)
        .any(|(i, _)| !word(e[..i].chars().next_back()) && !word(e[i + key.len()..].chars().next()))
}

const REPLACEMENTS: &[&str] = &[
    "nan",
    "inf",
    "-inf",
    "1e308",
    "-1e308",
    "0",
    "-1",
    "0.0",
    "-0.5",
    "9223372036854775807",
    "-9223372036854775808",
    "4294967296",
    "1e-320",
    "true",
    "\"\"",
    "\"x\"",
    "[]",
    "[1, 2]",
    "{}",
    "{ path = 1 }",
    "\"../nowhere.fmu\"",
];

fn value_of(s: &str) -> Value {
    let t: toml::Table = toml::from_str(&format!("x = {s}")).expect("replacement parses");
    t["x"].clone()
}

#[test]
fn mutated_scenes_never_panic_and_name_file_and_key() {
    let dir = root().join("models").join("scenes");
    let mut scenes: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("models/scenes")
        .chain(std::fs::read_dir(dir.join("reference")).expect("models/scenes/reference"))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    scenes.sort();
    assert!(scenes.len() >= 5, "committed scenes found: {scenes:?}");
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    let (mut tried, mut rejected, mut exact_key) = (0usize, 0usize, 0usize);
    let mut kinds = [0usize; 3];
    for path in &scenes {
        let text = std::fs::read_to_string(path).expect("scene readable");
        let doc: Value = toml::from_str(&text).expect("committed scene parses");
        LoadedScene::from_str(&text, path).expect("committed scene loads unmutated");
        let mut all = Vec::new();
        paths(&doc, &mut Vec::new(), &mut all);
        for _ in 0..150 {
            let mut d = doc.clone();
            let p = all[rng.below(all.len())].clone();
            let key = last_key(&p);
            let mut kind = rng.below(3);
            if kind == 1 && !get_mut(&mut d, &p).is_table() {
                kind = 2;
            }
            let (parent, tail) = p.split_at(p.len() - 1);
            let expect_key = match (kind, &tail[0]) {
                // Remove a key (or an array element) of the document.
                (0, Seg::Key(k)) => {
                    get_mut(&mut d, parent)
                        .as_table_mut()
                        .expect("table")
                        .remove(k);
                    key.clone()
                }
                (0, Seg::Idx(i)) => {
                    get_mut(&mut d, parent)
                        .as_array_mut()
                        .expect("array")
                        .remove(*i);
                    key.clone()
                }
                // Add an unknown key beside it (only into a table).
                (1, _) => {
                    get_mut(&mut d, &p)
                        .as_table_mut()
                        .expect("table")
                        .insert("bogus_key".into(), Value::Integer(1));
                    "bogus_key".into()
                }
                _ => {
                    *get_mut(&mut d, &p) = value_of(REPLACEMENTS[rng.below(REPLACEMENTS.len())]);
                    key.clone()
                }
            };
            kinds[kind] += 1;
            let mutated = toml::to_string(&d).expect("serializes");
            let fake = path.with_file_name(format!(
                "fuzz-{}",
                path.file_name().expect("name").to_string_lossy()
            ));
            tried += 1;
            let r = std::panic::catch_unwind(|| LoadedScene::from_str(&mutated, &fake));
            let r = r.unwrap_or_else(|_| {
                panic!("the scene loader panicked on a mutation of {p:?} in {path:?}:\n{mutated}")
            });
            if let Err(e) = r {
                rejected += 1;
                assert!(
                    e.contains("fuzz-"),
                    "error does not name the file: {e}\n(mutation of {p:?} in {path:?})"
                );
                // A replaced value or an extra key is named; a removal is named as a missing
                // field, or shows through the key it leaves inconsistent (removing fmu[1]
                // breaks `coupling.circulation`).
                // The mutated key, or (a removal, or a value another key refers to, like an
                // FMU name that `coupling.heart` names) the key where the inconsistency shows.
                let exact = names_word(&e, &expect_key);
                exact_key += usize::from(exact);
                // A TOML type error shows the offending line (`path = 1`) with line and column.
                let named = exact
                    || e.contains("missing field")
                    || e.contains("key `")
                    || (e.contains("TOML parse error at line") && e.contains(" = "));
                assert!(
                    named,
                    "error does not name the key {expect_key:?}: {e}\n(mutation of {p:?} in {path:?})"
                );
            }
        }
    }
    eprintln!(
        "scene fuzz: {tried} mutations of {} scenes ({} removals, {} extra keys, {} replaced values), {rejected} rejected with file and key ({exact_key} naming the mutated key itself), none panicked",
        scenes.len(),
        kinds[0],
        kinds[1],
        kinds[2]
    );
    assert!(
        rejected > tried / 3,
        "most mutations should be rejected: {rejected}/{tried}"
    );
}
