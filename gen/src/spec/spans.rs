//! Where every field of a spec file sits: field path -> byte range, for TOML (from
//! `toml::de::DeTable`) and JSON (a small scanner over the already-validated JSON text).

use std::ops::Range;
use toml::de::{DeTable, DeValue};

/// One located field: its path, the byte range of its value, and of its key (if any).
#[derive(Debug, Clone)]
pub(crate) struct Located {
    pub path: String,
    pub value: Range<usize>,
    pub key: Option<Range<usize>>,
    /// A table (TOML) or object (JSON).
    pub table: bool,
}

/// All fields of a file with their byte ranges, plus a byte -> (line, column) map.
#[derive(Debug, Default)]
pub(crate) struct SpanMap {
    pub fields: Vec<Located>,
    line_starts: Vec<usize>,
    text: String,
}

impl SpanMap {
    pub fn new(text: &str) -> Self {
        let mut line_starts = vec![0];
        for (i, b) in text.bytes().enumerate() {
            if b == b'\n' {
                line_starts.push(i + 1);
            }
        }
        SpanMap {
            fields: Vec::new(),
            line_starts,
            text: text.to_string(),
        }
    }

    /// 1-based line and column (in characters) of a byte offset.
    pub fn line_col(&self, offset: usize) -> (usize, usize) {
        let offset = offset.min(self.text.len());
        let line = match self.line_starts.binary_search(&offset) {
            Ok(i) => i,
            Err(i) => i.saturating_sub(1),
        };
        let start = self.line_starts.get(line).copied().unwrap_or(0);
        let col = self
            .text
            .get(start..offset)
            .map_or(offset - start, |s| s.chars().count());
        (line + 1, col + 1)
    }

    /// The deepest field whose key or value contains `offset`.
    pub fn path_at(&self, offset: usize) -> Option<&Located> {
        let contains = |r: &Range<usize>| r.start <= offset && offset < r.end.max(r.start + 1);
        self.fields
            .iter()
            .filter(|f| contains(&f.value) || f.key.as_ref().is_some_and(contains))
            .max_by_key(|f| (depth(&f.path), usize::MAX - (f.value.end - f.value.start)))
    }

    /// The deepest table whose value contains `offset` ("" for the document).
    pub fn table_at(&self, offset: usize) -> String {
        self.fields
            .iter()
            .filter(|f| {
                f.table && f.value.start <= offset && offset < f.value.end.max(f.value.start + 1)
            })
            .max_by_key(|f| depth(&f.path))
            .map(|f| f.path.clone())
            .unwrap_or_default()
    }

    /// Field path -> (line, column) of its value.
    pub fn positions(&self) -> std::collections::BTreeMap<String, (usize, usize)> {
        self.fields
            .iter()
            .map(|f| (f.path.clone(), self.line_col(f.value.start)))
            .collect()
    }
}

fn depth(path: &str) -> usize {
    path.bytes().filter(|b| *b == b'.' || *b == b'[').count() + usize::from(!path.is_empty())
}

fn join(prefix: &str, key: &str) -> String {
    if prefix.is_empty() {
        key.to_string()
    } else {
        format!("{prefix}.{key}")
    }
}

/// Records every field of a parsed TOML document.
pub(crate) fn toml_spans(text: &str, doc: &DeTable<'_>) -> SpanMap {
    let mut map = SpanMap::new(text);
    walk_table(doc, "", &mut map.fields);
    map
}

fn walk_table(t: &DeTable<'_>, prefix: &str, out: &mut Vec<Located>) {
    for (k, v) in t.iter() {
        let path = join(prefix, k.get_ref());
        walk_value(v.get_ref(), &path, v.span(), Some(k.span()), out);
    }
}

fn walk_value(
    v: &DeValue<'_>,
    path: &str,
    span: Range<usize>,
    key: Option<Range<usize>>,
    out: &mut Vec<Located>,
) {
    out.push(Located {
        path: path.to_string(),
        value: span,
        key,
        table: matches!(v, DeValue::Table(_)),
    });
    match v {
        DeValue::Table(t) => walk_table(t, path, out),
        DeValue::Array(a) => {
            for (i, e) in a.iter().enumerate() {
                walk_value(e.get_ref(), &format!("{path}[{i}]"), e.span(), None, out);
            }
        }
        _ => {}
    }
}

/// Records every field of a JSON document that `serde_json` has already accepted as
/// syntactically valid. Stops quietly at anything unexpected.
pub(crate) fn json_spans(text: &str) -> SpanMap {
    let mut map = SpanMap::new(text);
    let mut s = JsonScan {
        b: text.as_bytes(),
        i: 0,
        out: Vec::new(),
    };
    s.ws();
    let _ = s.value(String::new(), None);
    map.fields = s.out;
    map
}

struct JsonScan<'a> {
    b: &'a [u8],
    i: usize,
    out: Vec<Located>,
}

impl JsonScan<'_> {
    fn ws(&mut self) {
        while matches!(self.b.get(self.i), Some(b' ' | b'\t' | b'\n' | b'\r')) {
            self.i += 1;
        }
    }

    fn peek(&self) -> Option<u8> {
        self.b.get(self.i).copied()
    }

    /// Scans a string starting at `"`, returning its (unescaped) text.
    fn string(&mut self) -> Option<String> {
        let start = self.i;
        self.i += 1;
        loop {
            match self.peek()? {
                b'\\' => self.i += 2,
                b'"' => {
                    self.i += 1;
                    let raw = std::str::from_utf8(self.b.get(start..self.i)?).ok()?;
                    return serde_json::from_str(raw).ok();
                }
                _ => self.i += 1,
            }
        }
    }

    fn value(&mut self, path: String, key: Option<Range<usize>>) -> Option<()> {
        let start = self.i;
        let idx = self.out.len();
        self.out.push(Located {
            path: path.clone(),
            value: start..start,
            key,
            table: self.peek() == Some(b'{'),
        });
        match self.peek()? {
            b'{' => {
                self.i += 1;
                self.ws();
                if self.peek()? == b'}' {
                    self.i += 1;
                } else {
                    loop {
                        self.ws();
                        let ks = self.i;
                        let k = self.string()?;
                        let kr = ks..self.i;
                        self.ws();
                        if self.peek()? != b':' {
                            return None;
                        }
                        self.i += 1;
                        self.ws();
                        self.value(join(&path, &k), Some(kr))?;
                        self.ws();
                        match self.peek()? {
                            b',' => self.i += 1,
                            b'}' => {
                                self.i += 1;
                                break;
                            }
                            _ => return None,
                        }
                    }
                }
            }
            b'[' => {
                self.i += 1;
                self.ws();
                if self.peek()? == b']' {
                    self.i += 1;
                } else {
                    let mut n = 0;
                    loop {
                        self.ws();
                        self.value(format!("{path}[{n}]"), None)?;
                        n += 1;
                        self.ws();
                        match self.peek()? {
                            b',' => self.i += 1,
                            b']' => {
                                self.i += 1;
                                break;
                            }
                            _ => return None,
                        }
                    }
                }
            }
            b'"' => {
                self.string()?;
            }
            _ => {
                while matches!(self.peek(), Some(c) if !matches!(c, b',' | b']' | b'}' | b' ' | b'\t' | b'\n' | b'\r'))
                {
                    self.i += 1;
                }
            }
        }
        if let Some(l) = self.out.get_mut(idx) {
            l.value = start..self.i;
        }
        Some(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_paths_and_positions() {
        let text = "{\n  \"a\": [[1, 2],\n   [3, 4]],\n  \"t\": {\"x\": \"s\"}\n}";
        let m = json_spans(text);
        let pos = m.positions();
        assert_eq!(pos.get("a[1][0]"), Some(&(3, 5)));
        assert_eq!(pos.get("t.x"), Some(&(4, 14)));
        let off = text.find('4').unwrap_or(0);
        assert_eq!(m.path_at(off).map(|l| l.path.as_str()), Some("a[1][1]"));
    }

    #[test]
    fn toml_paths_and_positions() {
        let text = "x = 1\n[t]\ny = [1.0, 2.0]\n[[p]]\nn = \"a\"\n";
        let doc = DeTable::parse(text).unwrap();
        let m = toml_spans(text, doc.get_ref());
        let pos = m.positions();
        assert_eq!(pos.get("x"), Some(&(1, 5)));
        assert_eq!(pos.get("t.y[1]"), Some(&(3, 11)));
        assert_eq!(pos.get("p[0].n"), Some(&(5, 5)));
    }
}
