//! CSV encodings of `docs/FIXED_POINT.md` ("Text encodings").
//!
//! Header row of port names; input columns matched by name in any order (a missing, extra
//! or duplicate column is an error); outputs in spec order, no index column, LF line ends.
//! Real values are read as decimals and become raw codes by `floor(x 2^f + 1/2)`,
//! saturated (and counted); they are written as `%.17g`. Raw files hold decimal integers.

use crate::error::{Diagnostic, Error, Result};
use qforge_model::Format;
use std::collections::HashMap;
use std::io::Write;
use std::path::Path;

/// A port's name and format, as the CSV layer needs it.
#[derive(Debug, Clone, PartialEq)]
pub struct Column {
    /// Port name (header).
    pub name: String,
    /// Its format.
    pub format: Format,
}

/// Input samples read from a CSV, as raw codes.
#[derive(Debug, Clone, PartialEq)]
pub struct InputTable {
    /// Row-major raw codes, `samples x ports` in port order.
    pub codes: Vec<i64>,
    /// Number of samples (rows).
    pub samples: usize,
    /// How many values saturated on conversion, per port (real CSV only).
    pub saturated: Vec<usize>,
}

fn data_err(path: &Path, field: String, line: Option<usize>, msg: String, help: &str) -> Error {
    let mut d = Diagnostic::new(path.display().to_string(), field, msg).with_help(help);
    d.line = line;
    d.column = None;
    Error::Data(Box::new(d))
}

/// Reads an input CSV. `raw`: decimal integer codes (range-checked, out of range is an
/// error); otherwise real values converted per FIXED_POINT.md.
pub fn read_inputs(path: &Path, ports: &[Column], raw: bool) -> Result<InputTable> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut rdr = csv::ReaderBuilder::new()
        .has_headers(true)
        .trim(csv::Trim::All)
        .from_reader(file);
    let headers = rdr
        .headers()
        .map_err(|e| {
            data_err(
                path,
                String::new(),
                Some(1),
                format!("cannot read the header row: {e}"),
                "the first row must name the input ports",
            )
        })?
        .clone();
    let expected: Vec<&str> = ports.iter().map(|p| p.name.as_str()).collect();
    let mut col_of: HashMap<&str, usize> = HashMap::new();
    for (i, h) in headers.iter().enumerate() {
        if col_of.insert(h, i).is_some() {
            return Err(data_err(
                path,
                format!("column `{h}`"),
                Some(1),
                format!("duplicate column `{h}`"),
                "each input port appears exactly once in the header",
            ));
        }
    }
    let mut order = Vec::with_capacity(ports.len());
    for p in ports {
        match col_of.get(p.name.as_str()) {
            Some(&i) => order.push(i),
            None => {
                return Err(data_err(
                    path,
                    format!("column `{}`", p.name),
                    Some(1),
                    format!(
                        "missing column `{}`; the inputs are {}",
                        p.name,
                        expected.join(", ")
                    ),
                    "add a column for every input port, named as in the spec",
                ))
            }
        }
    }
    let mut codes = Vec::new();
    let mut saturated = vec![0usize; ports.len()];
    for h in headers.iter() {
        if !expected.contains(&h) {
            return Err(data_err(
                path,
                format!("column `{h}`"),
                Some(1),
                format!(
                    "unexpected column `{h}`; the inputs are {}",
                    expected.join(", ")
                ),
                "remove the column or rename it to an input port",
            ));
        }
    }
    let mut samples = 0usize;
    for (r, rec) in rdr.records().enumerate() {
        let line = r + 2;
        let rec = rec.map_err(|e| {
            data_err(
                path,
                String::new(),
                Some(line),
                format!("malformed row: {e}"),
                "every row has one value per header column",
            )
        })?;
        if rec.len() != headers.len() {
            return Err(data_err(
                path,
                String::new(),
                Some(line),
                format!("row has {} values, the header {}", rec.len(), headers.len()),
                "every row has one value per header column",
            ));
        }
        for (pi, (&ci, p)) in order.iter().zip(ports).enumerate() {
            let text = &rec[ci];
            let field = format!("column `{}`", p.name);
            if raw {
                let v: i64 = text.parse().map_err(|_| {
                    data_err(
                        path,
                        field.clone(),
                        Some(line),
                        format!("`{text}` is not a decimal integer raw code"),
                        "raw CSV holds integer codes (drop --raw for real values)",
                    )
                })?;
                if !p.format.contains(v as i128) {
                    return Err(data_err(
                        path,
                        field,
                        Some(line),
                        format!(
                            "raw code {v} does not fit {} (range {}..={})",
                            p.format,
                            p.format.min_raw(),
                            p.format.max_raw()
                        ),
                        "raw codes must lie in the port's format",
                    ));
                }
                codes.push(v);
            } else {
                let x: f64 = text.parse().map_err(|_| {
                    data_err(
                        path,
                        field.clone(),
                        Some(line),
                        format!("`{text}` is not a number"),
                        "real CSV holds decimal numbers",
                    )
                })?;
                let (v, sat) = p.format.from_real(x).map_err(|_| {
                    data_err(
                        path,
                        field,
                        Some(line),
                        format!("`{text}` is not finite"),
                        "use finite values",
                    )
                })?;
                if sat {
                    saturated[pi] += 1;
                }
                codes.push(v);
            }
        }
        samples += 1;
    }
    Ok(InputTable {
        codes,
        samples,
        saturated,
    })
}

/// `printf("%.17g", x)`: 17 significant digits, trailing zeros removed, exponent form
/// below 1e-4 or from 1e17.
pub fn format_g17(x: f64) -> String {
    if x == 0.0 {
        return if x.is_sign_negative() {
            "-0".into()
        } else {
            "0".into()
        };
    }
    if !x.is_finite() {
        return if x.is_nan() {
            "nan".into()
        } else if x > 0.0 {
            "inf".into()
        } else {
            "-inf".into()
        };
    }
    let e = format!("{:.16e}", x);
    let (mant, exp) = e.split_once('e').expect("exponent form");
    let exp: i32 = exp.parse().expect("exponent");
    if !(-4..17).contains(&exp) {
        let mant = trim_zeros(mant);
        format!(
            "{}e{}{:02}",
            mant,
            if exp < 0 { '-' } else { '+' },
            exp.abs()
        )
    } else {
        let prec = (16 - exp).max(0) as usize;
        trim_zeros(&format!("{:.*}", prec, x)).to_string()
    }
}

fn trim_zeros(s: &str) -> &str {
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.')
    } else {
        s
    }
}

/// Writes a CSV atomically (a temporary file renamed into place): header, then rows.
fn write_rows(
    path: &Path,
    names: &[String],
    rows: usize,
    mut cell: impl FnMut(usize, usize, &mut String),
) -> Result<()> {
    let mut text = String::with_capacity(rows * names.len() * 12 + 64);
    text.push_str(&names.join(","));
    text.push('\n');
    for r in 0..rows {
        for c in 0..names.len() {
            if c > 0 {
                text.push(',');
            }
            cell(r, c, &mut text);
        }
        text.push('\n');
    }
    write_atomic(path, text.as_bytes())
}

/// Writes real-valued outputs (`%.17g`), `values` row-major `rows x names.len()`.
pub fn write_real(path: &Path, names: &[String], values: &[f64]) -> Result<()> {
    let n = names.len().max(1);
    write_rows(path, names, values.len() / n, |r, c, s| {
        s.push_str(&format_g17(values[r * n + c]))
    })
}

/// Writes raw codes, `codes` row-major `rows x names.len()`.
pub fn write_raw(path: &Path, names: &[String], codes: &[i64]) -> Result<()> {
    let n = names.len().max(1);
    write_rows(path, names, codes.len() / n, |r, c, s| {
        use std::fmt::Write as _;
        let _ = write!(s, "{}", codes[r * n + c]);
    })
}

/// Writes a file via a sibling temporary file and a rename, so a reader never sees a
/// partial file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp{}", std::process::id()));
    let res = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = res {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(path, e));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    // The literals are C's printf output, digit for digit: their precision is the point.
    #[allow(clippy::excessive_precision)]
    fn g17_matches_printf() {
        // Values and their C printf("%.17g") text.
        for (x, want) in [
            (0.16024832811775319, "0.16024832811775319"),
            (5.8924670736159797e-05, "5.8924670736159797e-05"),
            (0.1, "0.10000000000000001"),
            (1.0, "1"),
            (-2.5, "-2.5"),
            (1e17, "1e+17"),
            (12345678901234567.0, "12345678901234568"),
            (0.0001, "0.0001"),
            (0.00001, "1.0000000000000001e-05"),
        ] {
            assert_eq!(format_g17(x), want, "{x}");
        }
    }
}
