//! The README's figures against the reports that commands wrote.
//!
//! A figure in README.md is followed by a marker naming where it comes from:
//!
//! ```text
//! 0.185 m <!-- figure reports/eval-drives-lias/report.json "family=all" "variant=raw / huber" median_m -->
//! ```
//!
//! The marker's words walk the JSON: a key of an object (or of the one
//! element left of an array); `key=value` keeps the elements of an array
//! whose `key` is `value`; `#N` takes an array's element N (from 0);
//! `[]` maps over an array; `min`, `max` or `len`
//! close a mapped list; a bare `/` divides the figures of the two paths
//! either side of it (`FILE PATH / FILE PATH`). The figure is the
//! last number written before the marker (since the one before it); the
//! walked value, rounded to as many decimals as the figure shows, must equal
//! it. A README without markers fails too.

use std::path::Path;

use serde_json::Value;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The words of a marker: bare, or in double quotes.
fn words(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut rest = text.trim();
    while !rest.is_empty() {
        if let Some(stripped) = rest.strip_prefix('"') {
            let end = stripped.find('"').unwrap_or(stripped.len());
            out.push(stripped[..end].to_string());
            rest = stripped.get(end + 1..).unwrap_or("").trim_start();
        } else {
            let end = rest.find(char::is_whitespace).unwrap_or(rest.len());
            out.push(rest[..end].to_string());
            rest = rest[end..].trim_start();
        }
    }
    out
}

/// Walk `path` from `value`; `Err` names the step that failed.
fn walk(value: &Value, path: &[String]) -> Result<Vec<Value>, String> {
    let mut current = vec![value.clone()];
    for step in path {
        let mut next = Vec::new();
        for v in &current {
            match step.as_str() {
                "[]" => next.extend(v.as_array().ok_or(format!("`[]` on a non-array: {v}"))?.iter().cloned()),
                "min" | "max" | "len" => {}
                _ if step.starts_with('#') => {
                    // An array's element by its index: `#0` the first.
                    let index: usize = step[1..].parse().map_err(|_| format!("`{step}`: not an index"))?;
                    let array = v.as_array().ok_or(format!("`{step}` on a non-array: {}", short(v)))?;
                    next.push(array.get(index).ok_or(format!("`{step}` beyond {} elements", array.len()))?.clone());
                }
                _ if step.contains('=') => {
                    // Filters the array (several in a row narrow it down).
                    let (key, want) = step.split_once('=').unwrap_or_default();
                    let array = v.as_array().ok_or(format!("`{step}` on a non-array"))?;
                    let kept: Vec<Value> =
                        array.iter().filter(|e| e.get(key).is_some_and(|v| matches(v, want))).cloned().collect();
                    if kept.is_empty() {
                        return Err(format!("no element with {key} = `{want}`"));
                    }
                    next.push(Value::Array(kept));
                }
                key if v.as_array().is_some_and(|a| a.len() == 1) => {
                    let one = &v.as_array().map(|a| a[0].clone()).unwrap_or_default();
                    next.push(one.get(key).ok_or(format!("no key `{key}` in {}", short(one)))?.clone());
                }
                key if v.is_array() => return Err(format!("`{key}` on {} elements: narrow them to one", short(v))),
                key => next.push(v.get(key).ok_or(format!("no key `{key}` in {}", short(v)))?.clone()),
            }
        }
        current = match step.as_str() {
            "min" | "max" => {
                let nums: Vec<f64> = current.iter().filter_map(Value::as_f64).collect();
                let pick = if step == "min" {
                    nums.iter().copied().fold(f64::INFINITY, f64::min)
                } else {
                    nums.iter().copied().fold(f64::NEG_INFINITY, f64::max)
                };
                vec![Value::from(pick)]
            }
            "len" => vec![Value::from(current.len() as f64)],
            _ => next,
        };
    }
    Ok(current)
}

/// Whether `v` is `want`: the same string, or the same number (`10` is `10.0`).
fn matches(v: &Value, want: &str) -> bool {
    v.as_str() == Some(want) || v.as_f64().is_some_and(|n| want.parse::<f64>().is_ok_and(|w| w == n))
}

fn short(v: &Value) -> String {
    v.to_string().chars().take(80).collect()
}

fn figure(words: &[String]) -> Result<f64, String> {
    if let Some(slash) = words.iter().position(|w| w == "/") {
        return Ok(figure(&words[..slash])? / figure(&words[slash + 1..])?);
    }
    let (file, path) = words.split_first().ok_or("an empty marker")?;
    let text = std::fs::read_to_string(root().join(file)).map_err(|e| format!("{file}: {e}"))?;
    let json: Value = serde_json::from_str(&text).map_err(|e| format!("{file}: {e}"))?;
    let values = walk(&json, path).map_err(|e| format!("{file}: {e}"))?;
    match values.as_slice() {
        [one] => one.as_f64().ok_or(format!("{file}: not a number: {}", short(one))),
        other => Err(format!("{file}: {} values, expected one", other.len())),
    }
}

/// The last number in `text`, and its decimals.
fn last_number(text: &str) -> Option<(f64, usize)> {
    let bytes: Vec<char> = text.chars().collect();
    let mut end = bytes.len();
    while end > 0 {
        if bytes[end - 1].is_ascii_digit() {
            let mut start = end;
            while start > 0 && (bytes[start - 1].is_ascii_digit() || bytes[start - 1] == '.') {
                start -= 1;
            }
            if start > 0 && (bytes[start - 1] == '-' || bytes[start - 1] == '+') {
                start -= 1;
            }
            // An exponent of a unit (`m^2`) is not a figure.
            if start > 0 && bytes[start - 1] == '^' {
                end = start - 1;
                continue;
            }
            let s: String = bytes[start..end].iter().collect();
            let s = s.trim_end_matches('.');
            let decimals = s.split_once('.').map_or(0, |(_, d)| d.len());
            return s.parse().ok().map(|v| (v, decimals));
        }
        end -= 1;
    }
    None
}

#[test]
fn every_readme_figure_with_a_marker_is_the_reports() {
    check_figures("README.md", 10);
}

#[test]
fn every_performance_figure_with_a_marker_is_the_reports() {
    check_figures("docs/performance.md", 5);
}

#[test]
fn the_readme_is_a_front_door_with_the_two_commands() {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let lines = readme.lines().count();
    assert!(lines <= 150, "README.md has {lines} lines; the manual goes in docs/guide.md");
    for command in ["cargo run --release -p conemap --features sim -- run", "scripts/test.sh"] {
        assert!(readme.contains(&format!("```sh\n{command}")), "README.md gives no `{command}` block");
    }
    let ci = std::fs::read_to_string(root().join(".ci/run")).unwrap();
    assert!(ci.lines().any(|l| l.trim_start().starts_with("scripts/test.sh")), ".ci/run does not run scripts/test.sh");
}

#[test]
fn every_guide_figure_with_a_marker_is_the_reports() {
    check_figures("docs/guide.md", 10);
}

/// Every marked figure of `doc` against its report; at least `least` of them.
fn check_figures(doc: &str, least: usize) {
    let readme = std::fs::read_to_string(root().join(doc)).unwrap_or_else(|e| panic!("{doc}: {e}"));
    let mut checked = 0;
    let mut wrong = Vec::new();
    let mut rest = readme.as_str();
    while let Some(at) = rest.find("<!-- figure ") {
        let before = &rest[..at];
        let after = &rest[at + "<!-- figure ".len()..];
        let Some(close) = after.find("-->") else {
            panic!("an unclosed figure marker: {}", &after[..80.min(after.len())])
        };
        let marker = &after[..close];
        let words = words(marker);
        match (last_number(before), figure(&words)) {
            (Some((written, decimals)), Ok(value)) => {
                let scale = 10f64.powi(decimals as i32);
                if ((value * scale).round() - (written * scale).round()).abs() > 0.5 {
                    wrong.push(format!("README says {written}, the report {value:.decimals$} ({marker})"));
                }
            }
            (None, _) => wrong.push(format!("no number before the marker ({marker})")),
            (_, Err(e)) => wrong.push(format!("{e} ({marker})")),
        }
        checked += 1;
        rest = &after[close + 3..];
    }
    assert!(checked >= least, "only {checked} figures of {doc} carry a marker");
    assert!(
        wrong.is_empty(),
        "{} of {checked} figures of {doc} disagree with their reports:\n{}",
        wrong.len(),
        wrong.join("\n")
    );
}

#[test]
fn the_marker_reader_finds_what_it_is_pointed_at() {
    assert_eq!(last_number("went from 0.24 to 0.09 m "), Some((0.09, 2)));
    assert_eq!(last_number("IoU 0.937, "), Some((0.937, 3)));
    assert_eq!(last_number("bias +0.190 m"), Some((0.19, 3)));
    assert_eq!(last_number("MSE 0.101 m^2 "), Some((0.101, 3)));
    let json: Value = serde_json::json!([{"family": "all", "variant": "raw", "median_m": 0.1849}, {"family": "x", "variant": "raw", "median_m": 1.0}]);
    let path: Vec<String> = ["family=all", "variant=raw", "median_m"].iter().map(|s| (*s).to_string()).collect();
    assert_eq!(walk(&json, &path), Ok(vec![Value::from(0.1849)]));
    let path: Vec<String> = ["[]", "median_m", "max"].iter().map(|s| (*s).to_string()).collect();
    assert_eq!(walk(&json, &path), Ok(vec![Value::from(1.0)]));
    assert_eq!(words(r#"a.json "family=all" median_m"#), vec!["a.json", "family=all", "median_m"]);
}

/// The relative link targets of markdown `text` (`[words](target)`),
/// outside fenced code blocks, without their `#anchor`; web links and
/// anchors of the page itself left out.
fn relative_links(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut fenced = false;
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        let mut rest = line;
        while !fenced && let Some(at) = rest.find("](") {
            let after = &rest[at + 2..];
            let end = after.find([')', ' ']).unwrap_or(after.len());
            let target = after[..end].split('#').next().unwrap_or("");
            if !target.is_empty() && !target.contains(':') {
                out.push(target.to_string());
            }
            rest = &after[end..];
        }
    }
    out
}

#[test]
fn every_relative_link_in_the_tracked_markdown_finds_its_file() {
    let listed = std::process::Command::new("git")
        .args(["ls-files", "-z", "--", "*.md"])
        .current_dir(root())
        .output()
        .expect("git ls-files");
    let files: Vec<String> =
        String::from_utf8_lossy(&listed.stdout).split('\0').filter(|f| !f.is_empty()).map(String::from).collect();
    assert!(files.len() > 20, "only {} markdown files tracked", files.len());
    let mut broken = Vec::new();
    let mut links = 0;
    for file in &files {
        let Ok(text) = std::fs::read_to_string(root().join(file)) else { continue };
        let dir = root().join(file).parent().map(Path::to_path_buf).unwrap_or_default();
        for target in relative_links(&text) {
            links += 1;
            if !dir.join(&target).exists() {
                broken.push(format!("{file}: {target}"));
            }
        }
    }
    assert!(links > 100, "only {links} relative links found");
    assert!(broken.is_empty(), "{} of {links} links lead nowhere:\n{}", broken.len(), broken.join("\n"));
}

#[test]
fn the_link_reader_takes_relative_targets_only() {
    let text = "see [a](docs/a.md#x) and [b](https://x.org) [c](#top)\n```\n[d](nowhere.md)\n```\n[e](../e.png \"t\")";
    assert_eq!(relative_links(text), ["docs/a.md", "../e.png"]);
}
