//! Comment lines of generated files within [`WIDTH`] columns: the last pass over every
//! emitted file (the views write each comment on one line; the reader gets them wrapped).
//!
//! - A comment line (`// ...`, `-- ...`, ` * ...`, `/* ... */` alone on its line) longer
//!   than [`WIDTH`] is wrapped at spaces into several comment lines with the same prefix.
//! - A trailing comment that makes its line too long moves, wrapped, above its code line
//!   (same indentation). The code line itself is never changed.
//!
//! The provenance header's `Command:` line stays whole, so that it can be copied and
//! found. A word longer than the width (a long path in the provenance header) stays whole. Comment
//! markers inside string literals (`"..."`) are not comments. Written by hand: a comment
//! wrapper that knows three comment syntaxes is smaller than any crate that would do it.

/// The widest comment line.
pub const WIDTH: usize = 100;

/// The comment syntax of a generated file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Syntax {
    /// Verilog: `//` line comments.
    Slashes,
    /// VHDL: `--` line comments.
    Dashes,
    /// C: `/* ... */` comments (one line each) and ` * ` lines of block comments.
    C,
}

impl Syntax {
    /// The syntax of a generated file from its extension (`None`: left as it is).
    pub fn of(path: &std::path::Path) -> Option<Syntax> {
        match path.extension()?.to_str()? {
            "v" | "sv" => Some(Syntax::Slashes),
            "vhd" => Some(Syntax::Dashes),
            "c" | "h" => Some(Syntax::C),
            _ => None,
        }
    }
}

/// Greedy word wrap of `text` into lines of at most `width` characters (a longer word on a
/// line of its own).
fn words(text: &str, width: usize) -> Vec<String> {
    let width = width.max(20);
    let mut out: Vec<String> = Vec::new();
    let mut line = String::new();
    for w in text.split(' ').filter(|w| !w.is_empty()) {
        if !line.is_empty() && line.len() + 1 + w.len() > width {
            out.push(std::mem::take(&mut line));
        }
        if !line.is_empty() {
            line.push(' ');
        }
        line.push_str(w);
    }
    if !line.is_empty() || out.is_empty() {
        out.push(line);
    }
    out
}

/// The byte offset of `marker` outside string literals, if any.
fn find_outside_strings(line: &str, marker: &str) -> Option<usize> {
    let b = line.as_bytes();
    let mut in_str = false;
    let mut i = 0;
    while i < b.len() {
        match b[i] {
            b'\\' if in_str => i += 1,
            b'"' => in_str = !in_str,
            _ if !in_str && line[i..].starts_with(marker) => return Some(i),
            _ => {}
        }
        i += 1;
    }
    None
}

fn indent_of(line: &str) -> &str {
    &line[..line.len() - line.trim_start().len()]
}

/// One line, wrapped: the lines that replace it.
fn wrap_line(line: &str, syntax: Syntax) -> Vec<String> {
    let text = line.trim_start().trim_start_matches(['/', '-', '*', ' ']);
    if line.chars().count() <= WIDTH || text.starts_with("Command: ") {
        return vec![line.to_string()];
    }
    let indent = indent_of(line);
    let body = line.trim_start();
    let room = |prefix: &str| WIDTH.saturating_sub(indent.len() + prefix.len());
    let lines = |prefix: &str, text: &str| -> Vec<String> {
        words(text, room(prefix))
            .into_iter()
            .map(|w| format!("{indent}{prefix}{w}").trim_end().to_string())
            .collect()
    };
    match syntax {
        Syntax::Slashes | Syntax::Dashes => {
            let marker = if syntax == Syntax::Slashes {
                "//"
            } else {
                "--"
            };
            let Some(at) = find_outside_strings(body, marker) else {
                return vec![line.to_string()];
            };
            let text = body[at + 2..].trim();
            let prefix = format!("{marker} ");
            let mut out = lines(&prefix, text);
            let code = body[..at].trim_end();
            if !code.is_empty() {
                out.push(format!("{indent}{code}"));
            }
            out
        }
        Syntax::C => {
            if let Some(rest) = body.strip_prefix("* ").or_else(|| body.strip_prefix("*\t")) {
                return lines(" * ", rest.trim())
                    .into_iter()
                    .map(|l| l.replacen(&format!("{indent} * "), &format!("{indent}* "), 1))
                    .collect();
            }
            let (Some(open), true) = (find_outside_strings(body, "/*"), body.ends_with("*/"))
            else {
                return vec![line.to_string()];
            };
            let text = body[open + 2..body.len() - 2].trim();
            if text.contains("*/") {
                return vec![line.to_string()];
            }
            // Three columns fewer, so that a one-line block still has room for ` */`.
            let mut out: Vec<String> = words(text, room(" * ").saturating_sub(3))
                .into_iter()
                .map(|w| format!("{indent} * {w}").trim_end().to_string())
                .collect();
            // `/* first` ... ` * last */`: the block's first line opens it.
            if let Some(first) = out.first_mut() {
                *first = first.replacen(&format!("{indent} * "), &format!("{indent}/* "), 1);
            }
            if out.len() == 1 {
                out[0].push_str(" */");
            } else {
                out.push(format!("{indent} */"));
            }
            let code = body[..open].trim_end();
            if !code.is_empty() {
                out.push(format!("{indent}{code}"));
            }
            out
        }
    }
}

/// Every comment line of `text` within [`WIDTH`] columns (see the module docs).
pub fn comments(text: &str, syntax: Syntax) -> String {
    let mut out = String::with_capacity(text.len() + text.len() / 16);
    for line in text.split_inclusive('\n') {
        let (body, nl) = match line.strip_suffix('\n') {
            Some(b) => (b, "\n"),
            None => (line, ""),
        };
        let wrapped = wrap_line(body, syntax);
        let n = wrapped.len();
        for (i, l) in wrapped.into_iter().enumerate() {
            out.push_str(&l);
            out.push_str(if i + 1 < n { "\n" } else { nl });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn widest_comment(text: &str, marker: &str) -> usize {
        text.lines()
            .filter(|l| l.contains(marker))
            .map(|l| l.chars().count())
            .max()
            .unwrap_or(0)
    }

    #[test]
    fn trailing_comments_move_above_their_code_wrapped() {
        let long = "word ".repeat(40);
        let v = format!("    localparam integer W = 19;  // {long}\n    wire x;\n");
        let w = comments(&v, Syntax::Slashes);
        assert!(widest_comment(&w, "//") <= WIDTH, "{w}");
        let lines: Vec<&str> = w.lines().collect();
        assert!(lines[0].starts_with("    // word word"), "{w}");
        assert_eq!(lines[lines.len() - 2], "    localparam integer W = 19;");
        assert_eq!(lines[lines.len() - 1], "    wire x;");
        assert_eq!(w.matches("word").count(), 40);
        // A comment marker in a string is code.
        let s = format!("    $display(\"a // b {long}\");\n");
        assert_eq!(comments(&s, Syntax::Slashes), s);
        let vhdl = format!("  signal x : signed(3 downto 0);  -- {long}\n");
        let w = comments(&vhdl, Syntax::Dashes);
        assert!(widest_comment(&w, "--") <= WIDTH, "{w}");
        assert!(w.ends_with("  signal x : signed(3 downto 0);\n"), "{w}");
    }

    #[test]
    fn c_comments_become_blocks() {
        let long = "word ".repeat(40);
        let c = format!("static const int32_t k = INT32_C(1); /* {long}*/\n");
        let w = comments(&c, Syntax::C);
        let lines: Vec<&str> = w.lines().collect();
        assert!(lines[0].starts_with("/* word"), "{w}");
        assert_eq!(lines[lines.len() - 2], " */");
        assert_eq!(
            lines[lines.len() - 1],
            "static const int32_t k = INT32_C(1);"
        );
        assert!(lines.iter().all(|l| l.len() <= WIDTH), "{w}");
        let doc = format!(" * Why: {long}\n");
        let w = comments(&doc, Syntax::C);
        assert!(
            w.lines().all(|l| l.starts_with(" * ") && l.len() <= WIDTH),
            "{w}"
        );
        let short = "int x; /* short */\n";
        assert_eq!(comments(short, Syntax::C), short);
        // The provenance command stays on one line.
        let cmd = format!(" * Command: qforge design {long}\n");
        assert_eq!(comments(&cmd, Syntax::C), cmd);
    }
}
