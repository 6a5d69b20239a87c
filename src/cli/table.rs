//! Plain-text tables for the terminal.

/// A column is numeric when every cell is a number or "-" (none): numbers are right-aligned
/// so their digits line up, text is left-aligned so it reads from where its header starts.
fn numeric_column(rows: &[Vec<String>], col: usize) -> bool {
    let mut any = false;
    for cell in rows.iter().filter_map(|r| r.get(col)) {
        let c = cell.trim();
        if c == "-" || c.is_empty() {
            continue;
        }
        if c.parse::<f64>().is_err() {
            return false;
        }
        any = true;
    }
    any
}

/// Columns as wide as their widest cell; numbers right-aligned, text left-aligned, each header
/// aligned as its column.
pub fn render(header: &[&str], rows: &[Vec<String>]) -> String {
    let cols = header.len();
    let mut width: Vec<usize> = header.iter().map(|h| h.chars().count()).collect();
    for row in rows {
        for (i, cell) in row.iter().enumerate().take(cols) {
            width[i] = width[i].max(cell.chars().count());
        }
    }
    let right: Vec<bool> = (0..cols).map(|c| numeric_column(rows, c)).collect();
    let line = |cells: Vec<&str>| -> String {
        let mut s = String::new();
        for (i, c) in cells.iter().enumerate().take(cols) {
            let pad = " ".repeat(width[i].saturating_sub(c.chars().count()));
            if i > 0 {
                s.push_str("  ");
            }
            if right[i] {
                s.push_str(&pad);
                s.push_str(c);
            } else {
                s.push_str(c);
                s.push_str(&pad);
            }
        }
        s.trim_end().to_string()
    };
    let mut out = line(header.to_vec());
    out.push('\n');
    out.push_str(&"-".repeat(width.iter().sum::<usize>() + 2 * cols.saturating_sub(1)));
    out.push('\n');
    for row in rows {
        out.push_str(&line(row.iter().map(String::as_str).collect()));
        out.push('\n');
    }
    out
}

/// A number with `digits` decimals, or "-" for none.
pub fn num(v: Option<f64>, digits: usize) -> String {
    match v {
        Some(x) if x.is_finite() => format!("{x:.digits$}"),
        _ => "-".to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Where each header and each cell starts (text) or ends (numbers), by character.
    fn starts(line: &str, word: &str) -> usize {
        line.find(word).map(|b| line[..b].chars().count()).unwrap()
    }

    #[test]
    fn text_columns_start_under_their_header_and_numbers_end_under_theirs() {
        let rows = vec![
            vec![
                "1".to_string(),
                "2026-12-17T16:00:00Z".to_string(),
                "quiet_standing".to_string(),
                "romberg = 1.500 ratio".to_string(),
            ],
            vec![
                "12".to_string(),
                "2026-12-17T16:10:00Z".to_string(),
                "weight_bearing".to_string(),
                "right_share_pct = 45.700 %".to_string(),
            ],
        ];
        let out = render(&["id", "started at", "kind", "key measures"], &rows);
        let lines: Vec<&str> = out.lines().collect();
        let (head, a, b) = (lines[0], lines[2], lines[3]);
        // the text columns begin where their headers begin
        assert_eq!(starts(head, "started at"), starts(a, "2026-12-17T16:00"));
        assert_eq!(starts(head, "kind"), starts(a, "quiet_standing"));
        assert_eq!(starts(head, "kind"), starts(b, "weight_bearing"));
        assert_eq!(starts(head, "key measures"), starts(a, "romberg"));
        assert_eq!(starts(head, "key measures"), starts(b, "right_share_pct"));
        // the id column is numeric: right-aligned, its header ending where the numbers end
        assert_eq!(starts(head, "id") + 2, starts(b, "12") + 2);
        assert_eq!(starts(a, "1 ") + 1, starts(b, "12") + 2);
        // the rule is as wide as the widest line
        let widest = lines.iter().map(|l| l.chars().count()).max().unwrap();
        assert_eq!(lines[1].chars().count(), widest);
    }

    #[test]
    fn a_column_of_numbers_and_dashes_is_numeric_and_one_of_words_is_not() {
        let rows = vec![
            vec!["r1x".to_string(), "0.01234".to_string(), "κ>10".to_string()],
            vec!["r2".to_string(), "-".to_string(), "".to_string()],
            vec!["r3".to_string(), "1.2e-3".to_string(), "ok".to_string()],
        ];
        assert!(!numeric_column(&rows, 0));
        assert!(numeric_column(&rows, 1));
        assert!(!numeric_column(&rows, 2));
        let out = render(&["param", "value (m)", "flags"], &rows);
        let lines: Vec<&str> = out.lines().collect();
        // "value (m)" is 9 wide: the numbers end where it ends, the flags start where theirs starts
        let end = |l: &str, w: &str| starts(l, w) + w.chars().count();
        assert_eq!(end(lines[0], "value (m)"), end(lines[2], "0.01234"));
        assert_eq!(end(lines[0], "value (m)"), end(lines[3], "-"));
        assert_eq!(starts(lines[0], "flags"), starts(lines[2], "κ>10"));
    }
}
