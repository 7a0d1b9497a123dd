//! Generic helpers for tables of rows: grouping rows by a key, printing
//! cells as an aligned text table, and reading a CSV file of numbers by
//! column name. Knows nothing of guns or studies; the table readers (claims,
//! rankings, sensitivity, statistics), the measured tables of a gun, the
//! records a fit reads and the commands' printed tables build on it.

/// Rows grouped by `key(row)`, groups in order of their first row and rows
/// in the order given.
pub fn group_rows<K: std::hash::Hash + Eq>(
    rows: impl IntoIterator<Item = usize>,
    key: impl Fn(usize) -> K,
) -> Vec<Vec<usize>> {
    let mut index: std::collections::HashMap<K, usize> = std::collections::HashMap::new();
    let mut groups: Vec<Vec<usize>> = Vec::new();
    for r in rows {
        let g = *index.entry(key(r)).or_insert_with(|| {
            groups.push(Vec::new());
            groups.len() - 1
        });
        groups[g].push(r);
    }
    groups
}

/// Rows of cells as a right-aligned text table.
pub fn aligned(rows: &[Vec<String>]) -> String {
    let widths: Vec<usize> = (0..rows.first().map_or(0, Vec::len))
        .map(|c| rows.iter().map(|r| r.get(c).map_or(0, |s| s.chars().count())).max().unwrap_or(0))
        .collect();
    let mut out = String::new();
    for r in rows {
        let line: Vec<String> = r.iter().zip(&widths).map(|(s, w)| format!("{s:>w$}")).collect();
        out.push_str(line.join("  ").trim_end());
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    #[test]
    fn groups_keep_the_order_of_their_first_row_and_rows_their_order() {
        let keys = [3, 1, 3, 2, 1, 3];
        assert_eq!(super::group_rows(0..keys.len(), |r| keys[r]), vec![vec![0, 2, 5], vec![1, 4], vec![3]]);
    }

    #[test]
    fn cells_are_right_aligned_per_column() {
        let rows = vec![vec!["a".to_string(), "bbb".to_string()], vec!["cc".to_string(), "d".to_string()]];
        assert_eq!(super::aligned(&rows), " a  bbb\ncc    d\n");
    }
}

/// A CSV file of numbers, read by column name: a header row, then one
/// record a line (`#` starts a comment line; fields are trimmed). Errors
/// name the file, the line and the column, the value and the fix.
#[derive(Debug, Clone)]
pub struct Csv {
    file: String,
    headers: Vec<String>,
    /// Each record's fields and its line in the file.
    records: Vec<(Vec<String>, u64)>,
}

/// Largest CSV file read (a measured record of a firing trial is far smaller).
pub const MAX_CSV_BYTES: u64 = 1 << 30;

impl Csv {
    /// Reads `path`; `shown` is how messages name it.
    pub fn read(path: &std::path::Path, shown: &str) -> Result<Csv, String> {
        let meta = std::fs::metadata(path).map_err(|e| format!("cannot read `{shown}`: {e}"))?;
        if meta.len() > MAX_CSV_BYTES {
            return Err(format!("`{shown}` has {} bytes; at most {MAX_CSV_BYTES} are read", meta.len()));
        }
        let bytes = std::fs::read(path).map_err(|e| format!("cannot read `{shown}`: {e}"))?;
        Csv::parse(&bytes, shown)
    }

    /// Parses CSV text (`shown` names it in messages). Comment lines are
    /// skipped here rather than by the reader, so every line number is the
    /// line's in the file.
    pub fn parse(bytes: &[u8], shown: &str) -> Result<Csv, String> {
        let mut reader = csv::ReaderBuilder::new()
            .has_headers(false)
            .delimiter(delimiter(bytes))
            .trim(csv::Trim::All)
            .flexible(true)
            .from_reader(bytes);
        let mut headers: Option<Vec<String>> = None;
        let mut records = Vec::new();
        for r in reader.records() {
            let r = r.map_err(|e| format!("`{shown}`: {}", csv_message(&e)))?;
            let line = r.position().map_or(0, |p| p.line());
            let comment = r.get(0).is_some_and(|f| f.starts_with('#'));
            if comment || r.iter().all(str::is_empty) {
                continue;
            }
            let fields: Vec<String> = r.iter().map(str::to_string).collect();
            match &headers {
                None => {
                    if let Some((i, h)) = fields.iter().enumerate().find(|(i, h)| fields[..*i].contains(h)) {
                        let first = fields.iter().position(|x| x == h).unwrap_or(0) + 1;
                        return Err(format!(
                            "`{shown}` line {line}: column `{h}` is named twice (columns {first} and {}); name each once",
                            i + 1
                        ));
                    }
                    headers = Some(fields);
                }
                Some(h) if h.len() != fields.len() => {
                    return Err(format!(
                    "`{shown}` line {line} has {} fields where the header has {}; give every row one value a column",
                    fields.len(),
                    h.len()
                ))
                }
                Some(_) => records.push((fields, line)),
            }
        }
        let headers = headers.ok_or_else(|| {
            format!("`{shown}` has no header row; its first line must name the columns (e.g. `t,gamma`)")
        })?;
        Ok(Csv { file: shown.to_string(), headers, records })
    }

    /// The column names, in file order.
    pub fn headers(&self) -> &[String] {
        &self.headers
    }

    /// Data rows (header and comments not counted).
    pub fn rows(&self) -> usize {
        self.records.len()
    }

    /// The line in the file of data row `row`.
    pub fn line(&self, row: usize) -> u64 {
        self.records.get(row).map_or(0, |r| r.1)
    }

    /// The file as messages name it.
    pub fn file(&self) -> &str {
        &self.file
    }

    /// Column `name` as finite numbers.
    pub fn column(&self, name: &str) -> Result<Vec<f64>, String> {
        let Some(c) = self.headers.iter().position(|h| h == name) else {
            return Err(format!(
                "`{}` has no column `{name}`; its columns are {}",
                self.file,
                self.headers.iter().map(|h| format!("`{h}`")).collect::<Vec<_>>().join(", ")
            ));
        };
        self.records
            .iter()
            .map(|(fields, line)| {
                let raw = fields.get(c).map(String::as_str).unwrap_or("");
                match raw.parse::<f64>() {
                    Ok(x) if x.is_finite() => Ok(x),
                    Ok(x) => Err(format!(
                        "`{}` line {line}, column `{name}`: {x} is not a finite number; remove the row or give its value",
                        self.file
                    )),
                    Err(_) if raw.contains(',') && raw.replacen(',', ".", 1).parse::<f64>().is_ok() => Err(format!(
                        "`{}` line {line}, column `{name}`: `{raw}` has a decimal comma; write `{}` (`.` is the decimal point)",
                        self.file,
                        raw.replacen(',', ".", 1)
                    )),
                    Err(_) => Err(format!(
                        "`{}` line {line}, column `{name}`: `{raw}` is not a number (SI units, `.` as the decimal point)",
                        self.file
                    )),
                }
            })
            .collect()
    }
}

/// The field delimiter: `,`, or `;` or a tab when the header line (the
/// first line that is neither blank nor a comment) has no comma but one of
/// those, as spreadsheets in many locales and tab-separated exports write.
fn delimiter(bytes: &[u8]) -> u8 {
    let header = bytes
        .split(|&b| b == b'\n')
        .map(|l| l.strip_suffix(b"\r").unwrap_or(l))
        .find(|l| !l.iter().all(u8::is_ascii_whitespace) && !l.trim_ascii_start().starts_with(b"#"));
    match header {
        Some(h) if !h.contains(&b',') && h.contains(&b';') => b';',
        Some(h) if !h.contains(&b',') && h.contains(&b'\t') => b'\t',
        _ => b',',
    }
}

fn csv_message(e: &csv::Error) -> String {
    match e.kind() {
        csv::ErrorKind::Utf8 { pos, .. } => {
            format!("line {} is not UTF-8 text", pos.as_ref().map_or(0, |p| p.line()))
        }
        _ => e.to_string(),
    }
}

#[cfg(test)]
mod csv_tests {
    use super::Csv;

    #[test]
    fn semicolons_and_tabs_delimit_a_header_without_commas_and_a_decimal_comma_is_named() {
        for text in [
            "time_s;gamma_rad;X_m\n0;1e-4;0.5\n0.001;2e-4;0.6\n",
            "time_s\tgamma_rad\tX_m\n0\t1e-4\t0.5\n0.001\t2e-4\t0.6\n",
        ] {
            let c = Csv::parse(text.as_bytes(), "t.csv").unwrap();
            assert_eq!(c.headers(), ["time_s", "gamma_rad", "X_m"]);
            assert_eq!(c.column("X_m").unwrap(), [0.5, 0.6]);
        }
        let c = Csv::parse(b"t;p\n0;0,5\n", "t.csv").unwrap();
        let e = c.column("p").unwrap_err();
        assert!(e.contains("line 2") && e.contains("decimal comma") && e.contains("`0.5`"), "{e}");
    }

    #[test]
    fn columns_are_read_by_name_with_comments_and_blanks_trimmed() {
        let c = Csv::parse(b"# a trial\nt, p\n0, 1.5\n# gap\n1e-3 ,2\n", "x.csv").unwrap();
        assert_eq!(c.column("t").unwrap(), vec![0.0, 1e-3]);
        assert_eq!(c.column("p").unwrap(), vec![1.5, 2.0]);
        assert_eq!(c.line(1), 5);
    }

    #[test]
    fn bad_tables_name_the_file_line_column_and_value() {
        let e = Csv::parse(b"t,p\n0,1\n1,x\n", "x.csv").unwrap().column("p").unwrap_err();
        assert!(e.contains("`x.csv` line 3, column `p`: `x` is not a number"), "{e}");
        let e = Csv::parse(b"t,p\n0,NaN\n", "x.csv").unwrap().column("p").unwrap_err();
        assert!(e.contains("line 2") && e.contains("not a finite number"), "{e}");
        let e = Csv::parse(b"t,p\n0,1\n", "x.csv").unwrap().column("q").unwrap_err();
        assert!(e.contains("no column `q`") && e.contains("`t`, `p`"), "{e}");
        let e = Csv::parse(b"t,p\n0,1,2\n", "x.csv").unwrap_err();
        assert!(e.contains("line 2 has 3 fields where the header has 2"), "{e}");
        let e = Csv::parse(b"t,t\n0,1\n", "x.csv").unwrap_err();
        assert!(e.contains("named twice"), "{e}");
        assert!(Csv::parse(b"", "x.csv").is_err());
        assert!(Csv::parse(b"t,p\n\xff,1\n", "x.csv").is_err());
    }
}
