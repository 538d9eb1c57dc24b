//! The library's messages name no command-line flags: a library error says what failed in the
//! library's terms, and the command line adds what to do about it in its own
//! (`src/cli/errors.rs`), so that another program using the crate reads no flags it does not
//! have. Read from the tokens of each file (string literals inside macros too: `format!`,
//! `#[error(..)]`), doc comments and `#[cfg(test)]` items left out.

use proc_macro2::{Delimiter, TokenStream, TokenTree};

use super::{root, rs_files};

/// Library files allowed to spell flags: a knob set's command-line form, which `render.json`
/// records as the set's name (`Knobs::flags`, `Knobs::from_flags`); the command line of
/// another program (the newer Mesa's dynamic loader, `NewerMesa::command`).
const ALLOWED: &[&str] = &["src/nerf/fast.rs", "src/gpu/newer_mesa.rs"];

/// Whether `text` holds a flag: `--` and a lower-case letter, not inside a longer run of dashes
/// or a word.
fn names_a_flag(text: &str) -> bool {
    let b = text.as_bytes();
    (0..b.len().saturating_sub(2)).any(|i| {
        b[i] == b'-'
            && b[i + 1] == b'-'
            && b[i + 2].is_ascii_lowercase()
            && (i == 0 || !(b[i - 1] == b'-' || b[i - 1].is_ascii_alphanumeric()))
    })
}

/// The string literals of `tokens` that name a flag, doc attributes and `#[cfg(test)]` items
/// skipped.
fn flag_literals(tokens: TokenStream, out: &mut Vec<String>) {
    let tt: Vec<TokenTree> = tokens.into_iter().collect();
    let mut i = 0;
    while i < tt.len() {
        // An attribute: `#` (`!`) [..].
        if let TokenTree::Punct(p) = &tt[i] {
            if p.as_char() == '#' {
                let mut j = i + 1;
                if matches!(&tt.get(j), Some(TokenTree::Punct(q)) if q.as_char() == '!') {
                    j += 1;
                }
                if let Some(TokenTree::Group(g)) = tt.get(j) {
                    if g.delimiter() == Delimiter::Bracket {
                        let inner = g.stream().to_string().replace(' ', "");
                        if inner.starts_with("doc") {
                            i = j + 1;
                            continue;
                        }
                        if inner == "cfg(test)" {
                            // The item it gates: up to and including its first `{ .. }` body.
                            let mut k = j + 1;
                            while k < tt.len()
                                && !matches!(&tt[k], TokenTree::Group(g) if g.delimiter() == Delimiter::Brace)
                            {
                                k += 1;
                            }
                            i = k + 1;
                            continue;
                        }
                    }
                }
            }
        }
        match &tt[i] {
            TokenTree::Group(g) => flag_literals(g.stream(), out),
            TokenTree::Literal(l) => {
                let s = l.to_string();
                if (s.starts_with('"') || s.starts_with('r')) && names_a_flag(&s) {
                    out.push(s);
                }
            }
            _ => {}
        }
        i += 1;
    }
}

fn flags_in(src: &str) -> Vec<String> {
    let mut out = Vec::new();
    flag_literals(src.parse().expect("tokenises"), &mut out);
    out
}

#[test]
fn library_messages_name_no_flags() {
    let found: Vec<String> = rs_files("src")
        .iter()
        .filter(|f| !f.starts_with("src/cli") && !f.ends_with("src/main.rs"))
        .filter(|f| !ALLOWED.iter().any(|a| f.ends_with(a)))
        .flat_map(|f| {
            let src = std::fs::read_to_string(root().join(f)).expect("reads");
            flags_in(&src)
                .into_iter()
                .map(move |l| format!("{}: {l}", f.display()))
        })
        .collect();
    assert!(
        found.is_empty(),
        "library string literals naming a flag (say it in the library's terms; the command line adds the flag):\n{}",
        found.join("\n")
    );
}

#[test]
fn the_flag_rule_sees_a_flag_in_a_macro_and_skips_docs_and_tests() {
    let src = r##"
        //! Pass --docs: a doc comment, not a message.
        /// --also a doc
        #[derive(Debug, thiserror::Error)]
        enum E { #[error("{0}: pass --format")] A(String) }
        fn f(x: u8) -> String { format!("{x} -- ok, a-- b, ---c") }
        fn g() -> &'static str { r#"raw --resume"# }
        #[cfg(test)]
        mod tests { fn t() { assert!("--shard 0/2".is_empty()); } }
        fn h() -> &'static str { "after the tests --fps" }
    "##;
    assert_eq!(
        flags_in(src),
        vec![
            "\"{0}: pass --format\"",
            "r#\"raw --resume\"#",
            "\"after the tests --fps\""
        ]
    );
}
