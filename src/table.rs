//! Generic helpers for tables of rows: grouping rows by a key, and printing
//! cells as an aligned text table. Knows nothing of guns, studies or files;
//! the table readers (claims, rankings, sensitivity, statistics) and the
//! commands' printed tables build on it.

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
