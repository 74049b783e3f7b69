//! CSV encodings of `docs/FIXED_POINT.md` ("Text encodings").
//!
//! Header row of port names; input columns matched by name in any order (a missing, extra
//! or duplicate column is an error); outputs in spec order, no index column, LF line ends.
//! Real values are read as decimals and become raw codes by `floor(x 2^f + 1/2)`,
//! saturated (and counted); they are written as `%.17g`. Raw files hold decimal integers.
//!
//! Every CSV qforge reads goes through this module's one reader (`csv` crate, header row,
//! errors naming file, line and column).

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

/// A located problem in a data file: `field` (e.g. a column), 1-based `line`, what is
/// wrong and what to do.
pub(crate) fn data_err(
    path: &Path,
    field: String,
    line: Option<usize>,
    msg: String,
    help: &str,
) -> Error {
    let mut d = Diagnostic::new(path.display().to_string(), field, msg).with_help(help);
    d.line = line;
    Error::Data(Box::new(d))
}

/// Opens a CSV with a header row: the one CSV reader of qforge (input vectors, `qforge
/// analyze` data, a backend's output codes, `qforge explore`'s tables). `trim`: cells are
/// trimmed of white space; `flexible`: rows may differ in length (the caller checks).
fn open(path: &Path, trim: bool, flexible: bool) -> Result<csv::Reader<std::fs::File>> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    Ok(csv::ReaderBuilder::new()
        .has_headers(true)
        .trim(if trim {
            csv::Trim::All
        } else {
            csv::Trim::None
        })
        .flexible(flexible)
        .from_reader(file))
}

/// The header row's names; `help` says what the first row must hold.
fn header(rdr: &mut csv::Reader<std::fs::File>, path: &Path, help: &str) -> Result<Vec<String>> {
    let h = rdr.headers().map_err(|e| {
        data_err(
            path,
            String::new(),
            Some(1),
            format!("cannot read the header row: {e}"),
            help,
        )
    })?;
    Ok(h.iter().map(str::to_string).collect())
}

/// Calls `f(line, record)` on every data row (lines from 2); a malformed row, or one whose
/// length is not `width`, is an error naming its line.
fn each_row(
    rdr: &mut csv::Reader<std::fs::File>,
    path: &Path,
    width: Option<usize>,
    mut f: impl FnMut(usize, &csv::StringRecord) -> Result<()>,
) -> Result<()> {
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
        if let Some(w) = width.filter(|w| rec.len() != *w) {
            return Err(data_err(
                path,
                String::new(),
                Some(line),
                format!("row has {} values, the header {w}", rec.len()),
                "every row has one value per header column",
            ));
        }
        f(line, &rec)?;
    }
    Ok(())
}

/// The column of every input port in the header, in port order; a missing, duplicate or
/// unexpected column is an error.
fn port_columns(path: &Path, headers: &[String], ports: &[Column]) -> Result<Vec<usize>> {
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
    if let Some(h) = headers.iter().find(|h| !expected.contains(&h.as_str())) {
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
    Ok(order)
}

/// One cell of an input CSV as a raw code of `p`'s format, and whether it saturated.
fn input_code(path: &Path, line: usize, p: &Column, text: &str, raw: bool) -> Result<(i64, bool)> {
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
        return Ok((v, false));
    }
    let x: f64 = text.parse().map_err(|_| {
        data_err(
            path,
            field.clone(),
            Some(line),
            format!("`{text}` is not a number"),
            "real CSV holds decimal numbers",
        )
    })?;
    p.format.from_real(x).map_err(|_| {
        data_err(
            path,
            field,
            Some(line),
            format!("`{text}` is not finite"),
            "use finite values",
        )
    })
}

/// Reads an input CSV. `raw`: decimal integer codes (range-checked, out of range is an
/// error); otherwise real values converted per FIXED_POINT.md.
pub fn read_inputs(path: &Path, ports: &[Column], raw: bool) -> Result<InputTable> {
    let mut rdr = open(path, true, false)?;
    let headers = header(&mut rdr, path, "the first row must name the input ports")?;
    let order = port_columns(path, &headers, ports)?;
    let mut codes = Vec::new();
    let mut saturated = vec![0usize; ports.len()];
    let mut samples = 0usize;
    each_row(&mut rdr, path, Some(headers.len()), |line, rec| {
        for (pi, (&ci, p)) in order.iter().zip(ports).enumerate() {
            let (v, sat) = input_code(path, line, p, &rec[ci], raw)?;
            saturated[pi] += sat as usize;
            codes.push(v);
        }
        samples += 1;
        Ok(())
    })?;
    Ok(InputTable {
        codes,
        samples,
        saturated,
    })
}

/// Named numeric columns of a CSV.
#[derive(Debug, Clone, PartialEq)]
pub struct Columns {
    /// Header names.
    pub names: Vec<String>,
    /// Column-major values.
    pub data: Vec<Vec<f64>>,
}

impl Columns {
    /// The column named `name`.
    pub fn get(&self, name: &str) -> Option<&[f64]> {
        self.names
            .iter()
            .position(|n| n == name)
            .map(|i| self.data[i].as_slice())
    }
}

/// Reads a CSV with a header row and numeric columns (errors name the file, the column
/// and the line).
pub fn read_columns(path: &Path) -> Result<Columns> {
    const HELP: &str = "the first row names the signals, one column each";
    let mut rdr = open(path, true, false)?;
    let names = header(&mut rdr, path, HELP)?;
    if names.is_empty() || names.iter().all(|n| n.is_empty()) {
        return Err(data_err(
            path,
            String::new(),
            Some(1),
            "no columns in the header row".into(),
            HELP,
        ));
    }
    for (i, n) in names.iter().enumerate() {
        if names[..i].contains(n) {
            return Err(data_err(
                path,
                format!("column `{n}`"),
                Some(1),
                format!("duplicate column `{n}`"),
                "name each signal once",
            ));
        }
    }
    let mut data = vec![Vec::new(); names.len()];
    each_row(&mut rdr, path, Some(names.len()), |line, rec| {
        for (c, text) in rec.iter().enumerate() {
            let v: f64 = text
                .parse()
                .ok()
                .filter(|v: &f64| v.is_finite())
                .ok_or_else(|| {
                    let d = Diagnostic::new(
                        path.display().to_string(),
                        format!("column `{}`", names[c]),
                        format!("`{text}` is not a finite number"),
                    )
                    .with_help("every value is a decimal number")
                    .at(line, c + 1);
                    Error::Data(Box::new(d))
                })?;
            data[c].push(v);
        }
        Ok(())
    })?;
    Ok(Columns { names, data })
}

/// Reads a raw-code CSV as [`write_raw`] writes it (a backend's output, a vector file):
/// the header names and each row's integer codes. Rows may differ in length (the caller
/// compares them with what it expects).
pub fn read_raw(path: &Path) -> Result<(Vec<String>, Vec<Vec<i64>>)> {
    let mut rdr = open(path, true, true)?;
    let names = header(&mut rdr, path, "the first row names the ports")?;
    let mut rows = Vec::new();
    each_row(&mut rdr, path, None, |line, rec| {
        let row: std::result::Result<Vec<i64>, _> = rec.iter().map(str::parse::<i64>).collect();
        rows.push(row.map_err(|_| {
            data_err(
                path,
                String::new(),
                Some(line),
                format!(
                    "not integer codes: `{}`",
                    rec.iter().collect::<Vec<_>>().join(",")
                ),
                "a raw CSV holds one integer code per port and row",
            )
        })?);
        Ok(())
    })?;
    Ok((names, rows))
}

/// Reads a CSV of serde records (the header names the fields), e.g. the tables `qforge
/// explore` writes; cells are taken as written.
pub fn read_records<T: serde::de::DeserializeOwned>(path: &Path) -> Result<Vec<T>> {
    let mut rdr = open(path, false, false)?;
    header(&mut rdr, path, "the first row names the fields")?;
    let mut rows = Vec::new();
    for (r, rec) in rdr.deserialize().enumerate() {
        rows.push(rec.map_err(|e| {
            data_err(
                path,
                String::new(),
                Some(r + 2),
                format!("malformed row: {e}"),
                "regenerate the file with the qforge command that wrote it",
            )
        })?);
    }
    Ok(rows)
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
    fn raw_rows_keep_their_length_and_skip_blank_lines() {
        let dir = crate::util::scratch::scratch_dir("csvio-test").unwrap();
        let p = dir.path().join("out.csv");
        std::fs::write(&p, "y, z\n1, -2\n3\n\n").unwrap();
        let (names, rows) = read_raw(&p).unwrap();
        assert_eq!(names, ["y", "z"]);
        assert_eq!(rows, [vec![1, -2], vec![3]]);
        std::fs::write(&p, "y\n1\nx\n").unwrap();
        let e = read_raw(&p).unwrap_err().to_string();
        assert!(
            e.contains(":3") || e.contains("not integer codes: `x`"),
            "{e}"
        );
        assert_eq!(
            read_raw(&p).unwrap_err().diagnostic().unwrap().line,
            Some(3)
        );
    }

    #[test]
    fn columns_name_the_line_and_column_of_a_bad_value() {
        let dir = crate::util::scratch::scratch_dir("csvio-test").unwrap();
        let p = dir.path().join("data.csv");
        std::fs::write(&p, "a,b\n1,2\n3,nan\n").unwrap();
        let d = read_columns(&p).unwrap_err();
        let d = d.diagnostic().unwrap();
        assert_eq!((d.line, d.column), (Some(3), Some(2)));
        assert_eq!(d.field, "column `b`");
        std::fs::write(&p, "a,b\n1,2\n3,4\n").unwrap();
        let c = read_columns(&p).unwrap();
        assert_eq!(c.get("b"), Some(&[2.0, 4.0][..]));
    }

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
