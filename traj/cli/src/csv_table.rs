//! The CSV files rdb-traj plots (`rolling_angle.csv`, `table5.csv`, the
//! what-if series), read through the csv crate (`model::format::csv_records`,
//! as the path files are): quoted fields (as a
//! spreadsheet saves them again) and CRLF are read as written, blank lines
//! are skipped, and every row keeps its line number for the messages.

/// A CSV's header (names trimmed) and its rows.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    pub names: Vec<String>,
    /// Each row with its line number, from 1 (the header's); of any
    /// length until [`Table::check_lengths`].
    pub rows: Vec<(usize, Vec<String>)>,
}

/// Why a text is not a table.
#[derive(Debug, Clone, PartialEq)]
pub enum TableError {
    /// Nothing but blank lines, not even a header.
    Empty,
    /// A row with another number of fields than the header.
    FieldCount {
        line: usize,
        found: usize,
        expected: usize,
    },
}

impl std::fmt::Display for TableError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            TableError::Empty => write!(f, "empty file: expected a header line"),
            TableError::FieldCount {
                line,
                found,
                expected,
            } => write!(
                f,
                "line {line} has {found} fields, the header has {expected}"
            ),
        }
    }
}

/// Reads `text` as a header line and rows, each field trimmed.
pub fn read(text: &str) -> Result<Table, TableError> {
    let mut records = model::format::csv_records(text, None).into_iter();
    let (_, names) = records.next().ok_or(TableError::Empty)?;
    Ok(Table {
        names,
        rows: records.collect(),
    })
}

impl Table {
    /// Whether every row has the header's number of fields (checked apart
    /// from [`read`], so that a reader can name a missing column first).
    pub fn check_lengths(&self) -> Result<(), TableError> {
        match self.rows.iter().find(|(_, f)| f.len() != self.names.len()) {
            Some((line, fields)) => Err(TableError::FieldCount {
                line: *line,
                found: fields.len(),
                expected: self.names.len(),
            }),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quoted_fields_crlf_and_blank_lines_read_as_a_spreadsheet_wrote_them() {
        let t =
            read("\"a\", b ,\"c, d\"\r\n\r\n  \n1,\"2\",\"say \"\"hi\"\"\"\r\n3,4,5\n").unwrap();
        assert_eq!(t.names, ["a", "b", "c, d"]);
        assert_eq!(
            t.rows,
            [
                (4, vec!["1".into(), "2".into(), "say \"hi\"".into()]),
                (5, vec!["3".into(), "4".into(), "5".into()]),
            ]
        );
    }

    #[test]
    fn a_row_of_another_length_is_named_by_its_line() {
        assert_eq!(read(" \n\n"), Err(TableError::Empty));
        assert_eq!(read("a,b\n1,2\n").unwrap().check_lengths(), Ok(()));
        assert_eq!(
            read("a,b\n1,2\n\n1,2,3\n").unwrap().check_lengths(),
            Err(TableError::FieldCount {
                line: 4,
                found: 3,
                expected: 2
            })
        );
    }
}
