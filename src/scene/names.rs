//! View names: what a capture file calls a view (`a/0001.png`, `/abs/x.jpg`, `..`) becomes the
//! stem of every file nerfpp writes for it (`pose/NAME.txt`, `NAME.png`), so a name read from a
//! file is reduced to a safe stem here before anything is written, and names are made unique.
//!
//! - A stem is the last path component of the name (`/` and `\` both separate; `.`, `..` and
//!   drive prefixes such as `C:` are dropped), without its extension, with control characters
//!   and `<>:"|?*` replaced by `_`, leading dots and trailing dots or spaces trimmed, at most
//!   [`MAX_STEM_BYTES`] bytes. A name with a NUL, or with nothing left, is refused.
//! - Views of one split whose stems collide (compared case-insensitively, as macOS and Windows
//!   file systems do) are named after their whole relative path instead (`a/0001.png` →
//!   `a_0001`), then with the extension (`0001.png`, `0001.jpg` → `0001_png`, `0001_jpg`), then
//!   numbered; every rename is returned so that `scene.json` can keep the mapping.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use super::dataset::{invalid, Dataset, DatasetError, View};

/// The longest stem: room for the longest suffix nerfpp adds (`_weights_sum.exr`, a temporary
/// file's `.…-PID-R.tmp`) within the usual 255-byte limit of a file name.
pub const MAX_STEM_BYTES: usize = 160;

fn clean_component(c: &str) -> String {
    let s: String = c
        .chars()
        .map(|ch| {
            if ch.is_control() || "<>:\"|?*".contains(ch) {
                '_'
            } else {
                ch
            }
        })
        .collect();
    let s = s
        .trim_start_matches(['.', ' '])
        .trim_end_matches(['.', ' ']);
    let mut end = s.len().min(MAX_STEM_BYTES);
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    s[..end].to_string()
}

/// The meaningful components of a name: split at `/` and `\`, without empty ones, `.`, `..`
/// and drive prefixes (`C:`).
fn components(raw: &str) -> Vec<&str> {
    raw.split(['/', '\\'])
        .filter(|c| !c.is_empty() && *c != "." && *c != "..")
        .filter(|c| !(c.len() == 2 && c.ends_with(':') && c.as_bytes()[0].is_ascii_alphabetic()))
        .collect()
}

/// `name` without its extension (a leading dot is not one).
fn split_ext(name: &str) -> (&str, Option<&str>) {
    match name.rfind('.') {
        Some(i) if i > 0 && i + 1 < name.len() => (&name[..i], Some(&name[i + 1..])),
        _ => (name, None),
    }
}

/// The safe stem of a view name (see the module doc), or why there is none.
pub fn safe_stem(raw: &str) -> Result<String, String> {
    if raw.contains('\0') {
        return Err("holds a NUL character".into());
    }
    // A name that ends in `.` or `..` names a folder, not a view.
    if let Some(end @ ("." | "..")) = raw.split(['/', '\\']).rfind(|c| !c.is_empty()) {
        return Err(format!("ends in `{end}`: it names a folder, not a file"));
    }
    let last = components(raw).pop().unwrap_or("");
    let stem = clean_component(split_ext(last).0);
    if stem.is_empty() {
        return Err("leaves no file name once its folders, dots and extension are removed".into());
    }
    Ok(stem)
}

/// Whether `name` can be used as a file stem as it is: [`safe_stem`] of it is itself.
pub fn is_safe(name: &str) -> bool {
    !name.is_empty()
        && !name.contains('\0')
        && components(name) == [name]
        && clean_component(name) == name
}

/// Refuses a name that is not a safe stem as it is (for writers: the last line of defence).
pub fn check(name: &str, path: &Path) -> Result<(), DatasetError> {
    if is_safe(name) {
        Ok(())
    } else {
        Err(invalid(
            path,
            format!(
                "view name `{}` is not a plain file name: nothing is written for it",
                name.escape_debug()
            ),
        ))
    }
}

fn long_name(raw: &str, with_ext: bool) -> String {
    let comps = components(raw);
    let n = comps.len();
    let parts: Vec<String> = comps
        .iter()
        .enumerate()
        .map(|(i, c)| {
            if i + 1 == n {
                let (stem, ext) = split_ext(c);
                match (with_ext, ext) {
                    (true, Some(e)) => format!("{}_{}", clean_component(stem), clean_component(e)),
                    _ => clean_component(stem),
                }
            } else {
                clean_component(c)
            }
        })
        .filter(|p| !p.is_empty())
        .collect();
    let s = parts.join("_");
    // The end of a long path is what tells views apart: keep it.
    let mut start = s.len().saturating_sub(MAX_STEM_BYTES);
    while !s.is_char_boundary(start) {
        start += 1;
    }
    s[start..].trim_start_matches(['_', '.']).to_string()
}

/// Replaces every view's `name` (as the capture file gives it) by a safe stem unique within
/// `views`; `path` is the file named in errors. Returns the renames that are not simply the
/// name's stem: (new name, name in the file).
pub fn assign(views: &mut [View], path: &Path) -> Result<Vec<(String, String)>, DatasetError> {
    let raw: Vec<String> = views.iter().map(|v| v.name.clone()).collect();
    let mut names = Vec::with_capacity(raw.len());
    for r in &raw {
        names.push(safe_stem(r).map_err(|why| {
            invalid(path, format!("view `{}`: its name {why}", r.escape_debug()))
        })?);
    }
    let key = |s: &str| s.to_lowercase();
    let collide = |names: &[String]| -> Vec<bool> {
        let mut count: HashMap<String, usize> = HashMap::new();
        for n in names {
            *count.entry(key(n)).or_default() += 1;
        }
        names.iter().map(|n| count[&key(n)] > 1).collect()
    };
    for with_ext in [false, true] {
        let hit = collide(&names);
        for (i, h) in hit.into_iter().enumerate() {
            if h {
                let l = long_name(&raw[i], with_ext);
                if !l.is_empty() {
                    names[i] = l;
                }
            }
        }
    }
    // Whatever still collides (the same name twice in one file) is numbered in order.
    let mut seen: BTreeMap<String, usize> = BTreeMap::new();
    let hit = collide(&names);
    for (i, h) in hit.into_iter().enumerate() {
        if h {
            let n = seen.entry(key(&names[i])).or_default();
            *n += 1;
            names[i] = format!("{}_{}", names[i], n);
        }
    }
    let mut renamed = Vec::new();
    for ((v, r), n) in views.iter_mut().zip(&raw).zip(names) {
        if safe_stem(r).ok().as_deref() != Some(n.as_str()) {
            renamed.push((n.clone(), r.clone()));
        }
        v.name = n;
    }
    Ok(renamed)
}

impl Dataset {
    /// Reduces every view's name (as the capture gives it) to a safe file stem, unique within
    /// its split ([`assign`]); the renames go to [`Dataset::view_names`] and a
    /// warning. `source` is the file named in errors.
    pub fn assign_names(&mut self, source: &Path) -> Result<(), DatasetError> {
        for (split, views) in &mut self.splits {
            let renamed = assign(views, source)?;
            if renamed.is_empty() {
                continue;
            }
            let shown: Vec<String> = renamed
                .iter()
                .take(4)
                .map(|(n, r)| format!("`{r}` → {n}"))
                .collect();
            self.warnings.push(format!(
                "split `{split}`: {} views share a file name with another view and are named after their path instead ({}{}); the mapping is in scene.json (`view_names`)",
                renamed.len(),
                shown.join(", "),
                if renamed.len() > 4 { ", …" } else { "" }
            ));
            self.view_names
                .entry(split.clone())
                .or_default()
                .extend(renamed);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_from_files_become_plain_stems() {
        for (raw, stem) in [
            ("0001.png", "0001"),
            ("a/b/0001.JPG", "0001"),
            ("/etc/passwd", "passwd"),
            ("C:\\\\data\\\\img 7.png", "img 7"),
            ("../../x.txt", "x"),
            ("..hidden.png", "hidden"),
            ("r_0", "r_0"),
            ("weird:name?.png", "weird_name_"),
            ("日本.jpg", "日本"),
        ] {
            assert_eq!(safe_stem(raw).as_deref(), Ok(stem), "{raw}");
            assert!(is_safe(stem), "{stem}");
        }
        for raw in ["..", "/", "a/..", ".", "", "nul\0.png", "./..."] {
            assert!(safe_stem(raw).is_err(), "{raw:?}");
        }
        for bad in ["../x", "/abs", "a/b", "..", "x\0", ".hidden", ""] {
            assert!(!is_safe(bad), "{bad:?}");
        }
        let long = "x".repeat(1000);
        assert_eq!(safe_stem(&long).unwrap().len(), MAX_STEM_BYTES);
    }

    fn view(name: &str) -> View {
        let id = crate::scene::geometry::IDENTITY;
        View::without_image(name.into(), 4, 4, id, id)
    }

    #[test]
    fn colliding_stems_are_told_apart_by_their_folders_then_extensions() {
        let mut vs: Vec<View> = [
            "a/0001.png",
            "b/0001.png",
            "c/0002.png",
            "x.png",
            "x.jpg",
            "A/0003.png",
            "a/0003.png",
            "d.png",
            "d.png",
        ]
        .iter()
        .map(|n| view(n))
        .collect();
        let renamed = assign(&mut vs, Path::new("cams.json")).unwrap();
        let names: Vec<&str> = vs.iter().map(|v| v.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "a_0001",
                "b_0001",
                "0002",
                "x_png",
                "x_jpg",
                "A_0003_png_1",
                "a_0003_png_2",
                "d_png_1",
                "d_png_2"
            ]
        );
        assert!(renamed.contains(&("a_0001".into(), "a/0001.png".into())));
        assert!(!renamed.iter().any(|(n, _)| n == "0002"));
        let lower: std::collections::HashSet<String> =
            names.iter().map(|n| n.to_lowercase()).collect();
        assert_eq!(lower.len(), names.len());
        let e = assign(&mut [view("ok"), view("sub/..")], Path::new("cams.json"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("cams.json") && e.contains("sub/.."), "{e}");
    }
}
