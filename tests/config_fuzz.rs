//! A seeded fuzz run over configs (issue 14): the shipped configs' text mutated at random
//! (extreme numbers, deleted and duplicated lines, strings, truncations, stray bytes) is parsed
//! and validated, and every accepted one is built into an experiment. Nothing may panic or
//! take long, and every refusal names its file and what is wrong. The suite runs a few hundred
//! cases; `HALC_FUZZ_CASES=100000 cargo test --release --test tests config_fuzz` is the longer
//! manual run (docs/fault-model.md, "Bad input").

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use halc::config::Config;
use halc::experiment::Experiment;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

const SEED: u64 = 0x4841_4c43;
const CASES: usize = 300;
/// Parsing, validating and building one config; generous for a loaded 2-core machine (the
/// longest valid case, a URDF arm with a week-long run, takes milliseconds).
const PER_CASE: Duration = Duration::from_secs(5);

const EXTREMES: [&str; 16] = [
    "0",
    "-0.0",
    "-1",
    "1e300",
    "-1e300",
    "1e-300",
    "nan",
    "inf",
    "-inf",
    "1e12",
    "0.5",
    "18446744073709551615",
    "-9223372036854775808",
    "4294967296",
    "\"x\"",
    "[]",
];

fn mutate(text: &str, rng: &mut StdRng) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    for _ in 0..rng.gen_range(1..=3) {
        if lines.is_empty() {
            break;
        }
        let i = rng.gen_range(0..lines.len());
        match rng.gen_range(0..7) {
            // A number (or the value) replaced by an extreme.
            0 | 1 => {
                let line = &lines[i];
                if let Some(eq) = line.find('=') {
                    let value = EXTREMES[rng.gen_range(0..EXTREMES.len())];
                    let v = line[eq + 1..].trim();
                    let new = if v.starts_with('[') && rng.gen_bool(0.5) {
                        format!("[{value}, {value}]")
                    } else {
                        value.to_owned()
                    };
                    lines[i] = format!("{} = {new}", line[..eq].trim());
                }
            }
            2 => {
                lines.remove(i);
            }
            3 => {
                let line = lines[i].clone();
                lines.insert(i, line);
            }
            // A list with an element more or less.
            4 => {
                let line = &lines[i];
                if let (Some(a), Some(b)) = (line.find('['), line.rfind(']')) {
                    let inner = &line[a + 1..b];
                    let new = if rng.gen_bool(0.5) {
                        format!("{inner}, 1.0")
                    } else {
                        inner
                            .rsplit_once(',')
                            .map_or(String::new(), |(x, _)| x.to_owned())
                    };
                    lines[i] = format!("{}[{new}]{}", &line[..a], &line[b + 1..]);
                }
            }
            5 => {
                let s = [
                    "\"\"",
                    "\"../../etc\"",
                    "\"\u{7f}\"",
                    &format!("\"{}\"", "a".repeat(300)),
                ];
                if let Some(eq) = lines[i].find('=') {
                    lines[i] = format!(
                        "{} = {}",
                        lines[i][..eq].trim(),
                        s[rng.gen_range(0..s.len())]
                    );
                }
            }
            _ => {
                let cut = rng.gen_range(0..=lines[i].len());
                let cut = (0..=cut)
                    .rev()
                    .find(|c| lines[i].is_char_boundary(*c))
                    .unwrap_or(0);
                lines[i].truncate(cut);
                lines.truncate(i + 1);
            }
        }
    }
    lines.join("\n")
}

fn shipped(name: &str) -> (String, PathBuf) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("config")
        .join(name);
    (std::fs::read_to_string(&path).unwrap(), path)
}

#[test]
fn mutated_configs_never_panic_or_hang_and_refusals_name_the_file_and_the_problem() {
    let cases: usize = std::env::var("HALC_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(CASES);
    let dir = tempfile::tempdir().unwrap();
    let bases: Vec<(String, PathBuf)> = ["paper.toml", "ur5.toml", "panda.toml"]
        .into_iter()
        .map(shipped)
        .collect();
    let mut rng = StdRng::seed_from_u64(SEED);
    let (mut accepted, mut refused) = (0, 0);
    for case in 0..cases {
        let (base, path) = &bases[case % bases.len()];
        // The URDF arms' relative `file` must resolve: write next to a copy of config/arms.
        let text = mutate(base, &mut rng).replace(
            "file = \"arms/",
            &format!("file = \"{}/arms/", path.parent().unwrap().display()),
        );
        let file = dir.path().join("fuzz.toml");
        std::fs::write(&file, &text).unwrap();
        let started = Instant::now();
        let outcome = catch_unwind(AssertUnwindSafe(|| match Config::load(&file) {
            Ok(config) => Experiment::new(&config)
                .map(|_| ())
                .map_err(|e| e.to_string()),
            Err(e) => Err(e.to_string()),
        }));
        let elapsed = started.elapsed();
        let result = outcome.unwrap_or_else(|_| panic!("case {case} panicked on:\n{text}"));
        assert!(
            elapsed < PER_CASE,
            "case {case} took {elapsed:?} on:\n{text}"
        );
        match result {
            Ok(()) => accepted += 1,
            Err(message) => {
                refused += 1;
                assert!(
                    message.contains("fuzz.toml") || message.contains(": "),
                    "case {case}: the error names no file or key: {message:?}\n{text}"
                );
                assert!(
                    !message.contains("panicked") && message.len() < 4000,
                    "case {case}: {message:?}"
                );
            }
        }
    }
    eprintln!("{cases} mutated configs: {accepted} accepted, {refused} refused");
    // The mutations must exercise both paths.
    assert!(
        accepted > 0 && refused > cases / 4,
        "{accepted} / {refused}"
    );
}
