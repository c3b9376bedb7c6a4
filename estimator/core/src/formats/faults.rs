//! `faults.csv`: the fault timeline written beside a dataset, so that every
//! later stage (VIO evaluation, MUSE training windows, reports) knows what was
//! injected when.
//!
//! ```text
//! #start [ns],end [ns],kind,intensity,parameters
//! 20000000000,22000000000,imu_dropout,1.0,burst_s=0.1
//! 30000000000,40000000000,lighting,0.8,mode=flicker;frequency_hz=5.0
//! 45000000000,46000000000,frame_drop,0.5,
//! ```
//!
//! One row per fault interval `[start, end)`, both integer nanoseconds from
//! the recording start, rows sorted by start (faults may share a start and
//! overlap). `kind` is the fault kind's snake_case name (as in the scenario
//! file), `intensity` its severity in `[0, 1]`, and `parameters` the kind's
//! parameters as `key=value` pairs joined by `;` (empty when the kind has
//! none). A vector value is its numbers separated by single spaces
//! (`rotation_deg=1.0 0.0 -2.0`; a floor path `path_m=x0 y0 x1 y1 ...`).
//! With pandas: `pd.read_csv(path, keep_default_na=False)` keeps empty
//! parameters as `""`, and `row.parameters.split(";")` then `split("=", 1)`
//! gives the pairs.
//!
//! A schedule without faults is a header-only file and reads back as an empty
//! list. Readers check the header, integer times, `end > start`, starts that
//! never decrease, an intensity in `[0, 1]`, a kind of lower-case letters,
//! digits and `_`, and the `key=value` syntax; writers sort by start (stably)
//! and refuse what the reader would refuse.

use std::path::Path;

use super::text_table::{Cell, RowRules, TableFormat, TableWriter, read_table_with, write_rows};
use super::{FormatError, FormatErrorKind};

/// EuRoC's CSV conventions: the tables of a dataset folder read alike.
static FAULTS_TABLE: TableFormat =
    TableFormat::euroc_csv(&["start [ns]", "end [ns]", "kind", "intensity", "parameters"]);

/// Faults may share a start time and a schedule may be empty; the order by
/// start is checked here rather than by the table reader.
const FAULT_ROWS: RowRules = RowRules {
    strictly_increasing_time: false,
    rows_required: false,
};

const END_FIELD: usize = 1;
const KIND_FIELD: usize = 2;
const INTENSITY_FIELD: usize = 3;
const PARAMETERS_FIELD: usize = 4;

/// One fault interval of a recording, as `faults.csv` stores it.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultRecord {
    /// First instant affected, nanoseconds from the recording start
    /// (inclusive).
    pub start_ns: i64,
    /// End of the interval, nanoseconds from the recording start (exclusive);
    /// after `start_ns`.
    pub end_ns: i64,
    /// The fault kind's snake_case name, e.g. `imu_dropout`.
    pub kind: String,
    /// Severity in `[0, 1]`; what it means depends on the kind (see
    /// `muse_sim::faults`).
    pub intensity: f64,
    /// The kind's parameters, `key=value` pairs joined by `;`, e.g.
    /// `mode=flicker;frequency_hz=5.0`; empty when there are none.
    pub parameters: String,
}

impl FaultRecord {
    /// The `(key, value)` pairs of [`FaultRecord::parameters`], in order.
    pub fn parameter_pairs(&self) -> impl Iterator<Item = (&str, &str)> {
        self.parameters
            .split(';')
            .filter(|pair| !pair.is_empty())
            .map(|pair| pair.split_once('=').unwrap_or((pair, "")))
    }

    /// The value of parameter `key`, if the record has it.
    pub fn parameter(&self, key: &str) -> Option<&str> {
        self.parameter_pairs()
            .find(|(k, _)| *k == key)
            .map(|(_, value)| value)
    }

    /// Why this record cannot be stored, naming the column, if it cannot.
    fn problem(&self) -> Option<(&'static str, String)> {
        let column = |field: usize| FAULTS_TABLE.columns[field];
        if self.end_ns <= self.start_ns {
            return Some((
                column(END_FIELD),
                format!(
                    "end {} ns is not after start {} ns",
                    self.end_ns, self.start_ns
                ),
            ));
        }
        if let Some(reason) = kind_problem(&self.kind) {
            return Some((column(KIND_FIELD), format!("{:?} {reason}", self.kind)));
        }
        if !(0.0..=1.0).contains(&self.intensity) {
            return Some((
                column(INTENSITY_FIELD),
                format!("{:?} {INTENSITY_EXPECTED}", self.intensity),
            ));
        }
        parameters_problem(&self.parameters).map(|reason| {
            (
                column(PARAMETERS_FIELD),
                format!("{:?}: {reason}", self.parameters),
            )
        })
    }
}

const INTENSITY_EXPECTED: &str = "is not an intensity in [0, 1]";

/// Why `kind` is not a fault kind name, if it is not.
fn kind_problem(kind: &str) -> Option<&'static str> {
    if kind.is_empty() {
        Some("is empty, expected a fault kind such as imu_dropout")
    } else if !kind
        .bytes()
        .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_')
    {
        Some("is not a fault kind: expected lower-case letters, digits and `_`")
    } else {
        None
    }
}

/// Why `parameters` is not `key=value` pairs joined by `;`, if it is not.
fn parameters_problem(parameters: &str) -> Option<&'static str> {
    if parameters.is_empty() {
        return None;
    }
    if parameters.trim() != parameters {
        return Some("leading or trailing whitespace would be trimmed on reading");
    }
    if parameters.chars().any(|c| c == ',' || c.is_control()) {
        return Some("commas and control characters are not allowed");
    }
    for pair in parameters.split(';') {
        let Some((key, value)) = pair.split_once('=') else {
            return Some("expected key=value pairs joined by `;`");
        };
        let key_ok = !key.is_empty() && key.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_');
        if !key_ok {
            return Some("a key is not letters, digits and `_`");
        }
        if value.is_empty() || value.contains('=') {
            return Some("a value is empty or holds `=`");
        }
    }
    None
}

/// Reads a `faults.csv`: one [`FaultRecord`] per row, in file order (sorted
/// by start). A header-only file gives an empty list.
pub fn read_faults_csv(path: impl AsRef<Path>) -> Result<Vec<FaultRecord>, FormatError> {
    let mut previous_start_ns = None;
    read_table_with(path.as_ref(), &FAULTS_TABLE, FAULT_ROWS, |start_ns, row| {
        if let Some(previous_ns) = previous_start_ns
            && start_ns < previous_ns
        {
            return Err(row.bad_number(
                0,
                "a start not before the previous row's (rows are sorted by start)",
            ));
        }
        previous_start_ns = Some(start_ns);
        let end_ns = row.nanoseconds(END_FIELD)?;
        if end_ns <= start_ns {
            return Err(row.bad_number(END_FIELD, "integer nanoseconds after the row's start"));
        }
        let kind = row.text(KIND_FIELD)?;
        if let Some(reason) = kind_problem(kind) {
            return Err(row.bad_text(KIND_FIELD, reason));
        }
        let intensity = row.number(INTENSITY_FIELD)?;
        if !(0.0..=1.0).contains(&intensity) {
            return Err(row.bad_number(INTENSITY_FIELD, "an intensity in [0, 1]"));
        }
        let parameters = row.optional_text(PARAMETERS_FIELD);
        if let Some(reason) = parameters_problem(parameters) {
            return Err(row.bad_text(PARAMETERS_FIELD, reason));
        }
        Ok(FaultRecord {
            start_ns,
            end_ns,
            kind: kind.to_owned(),
            intensity,
            parameters: parameters.to_owned(),
        })
    })
}

/// Writes `records` as a `faults.csv`, sorted by start (records with equal
/// starts keep their order). An empty slice writes the header alone. A record
/// the reader would refuse (end not after start, intensity outside `[0, 1]`,
/// a bad kind or parameters) is refused before the file is created, with the
/// line it would have had.
pub fn write_faults_csv(
    path: impl AsRef<Path>,
    records: &[FaultRecord],
) -> Result<(), FormatError> {
    let path = path.as_ref();
    let mut sorted: Vec<&FaultRecord> = records.iter().collect();
    sorted.sort_by_key(|record| record.start_ns);
    for (index, record) in sorted.iter().enumerate() {
        if let Some((key, reason)) = record.problem() {
            // Line 1 is the header.
            return Err(FormatError::new(
                path,
                Some(index + 2),
                None,
                FormatErrorKind::InvalidValue {
                    key: key.to_owned(),
                    reason,
                },
            ));
        }
    }
    write_rows(
        TableWriter::create_with(path, &FAULTS_TABLE, FAULT_ROWS),
        sorted,
        |writer, record| {
            writer.push(
                record.start_ns,
                &[
                    Cell::Integer(record.end_ns),
                    Cell::Text(&record.kind),
                    Cell::Number(record.intensity),
                    Cell::OptionalText(&record.parameters),
                ],
            )
        },
        TableWriter::finish,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formats::test_support::{TempDir, assert_error_at, assert_refused};

    const HEADER: &str = "#start [ns],end [ns],kind,intensity,parameters\n";

    fn record(
        start_ns: i64,
        end_ns: i64,
        kind: &str,
        intensity: f64,
        parameters: &str,
    ) -> FaultRecord {
        FaultRecord {
            start_ns,
            end_ns,
            kind: kind.to_owned(),
            intensity,
            parameters: parameters.to_owned(),
        }
    }

    fn examples() -> Vec<FaultRecord> {
        vec![
            record(
                20_000_000_000,
                22_000_000_000,
                "imu_dropout",
                1.0,
                "burst_s=0.1",
            ),
            record(
                30_000_000_000,
                40_000_000_000,
                "lighting",
                0.8,
                "mode=flicker;frequency_hz=5.0;light=2",
            ),
            record(30_000_000_000, 31_000_000_001, "frame_drop", 0.5, ""),
            record(
                0,
                60_000_000_000,
                "extrinsic_error",
                0.1 + 0.2,
                "rotation_deg=1.0 0.0 -2.5e-7;translation_m=0.01 0.0 0.0",
            ),
            record(
                -5,
                1,
                "occluder",
                0.0,
                "size_m=0.5 0.3 1.75;path_m=0.0 0.0 1.0 1.0",
            ),
        ]
    }

    #[test]
    fn fault_timeline_round_trips_identically_sorted_by_start() {
        let records = examples();
        assert!(records.len() >= 3, "the round trip needs examples");
        let dir = TempDir::new();
        let path = dir.path("faults.csv");
        write_faults_csv(&path, &records).expect("the records are valid");
        let read = read_faults_csv(&path).expect("the written file reads back");
        let mut expected = records.clone();
        expected.sort_by_key(|r| r.start_ns);
        assert_eq!(read, expected);
        // Equal starts keep their order: lighting before frame_drop.
        let kinds: Vec<&str> = read.iter().map(|r| r.kind.as_str()).collect();
        assert_eq!(
            kinds,
            [
                "occluder",
                "extrinsic_error",
                "imu_dropout",
                "lighting",
                "frame_drop"
            ]
        );
        let text = std::fs::read_to_string(&path).expect("readable");
        assert!(text.starts_with(HEADER), "{text}");
        assert!(
            text.contains("\n30000000000,31000000001,frame_drop,0.5,\n"),
            "{text}"
        );
        // Writing what was read gives the same bytes.
        let again = dir.path("again.csv");
        write_faults_csv(&again, &read).expect("valid");
        assert_eq!(std::fs::read(&again).ok(), std::fs::read(&path).ok());
    }

    #[test]
    fn empty_schedule_writes_a_header_only_file_that_reads_as_no_faults() {
        let dir = TempDir::new();
        let path = dir.path("faults.csv");
        write_faults_csv(&path, &[]).expect("an empty timeline is valid");
        assert_eq!(std::fs::read_to_string(&path).ok().as_deref(), Some(HEADER));
        assert_eq!(read_faults_csv(&path).expect("reads").len(), 0);
    }

    #[test]
    fn parameters_split_into_key_value_pairs() {
        let r = record(0, 1, "lighting", 1.0, "mode=ramp;light=0");
        assert_eq!(
            r.parameter_pairs().collect::<Vec<_>>(),
            [("mode", "ramp"), ("light", "0")]
        );
        assert_eq!(r.parameter("light"), Some("0"));
        assert_eq!(r.parameter("frequency_hz"), None);
        assert_eq!(
            record(0, 1, "frame_drop", 1.0, "")
                .parameter_pairs()
                .count(),
            0
        );
    }

    #[test]
    fn real_world_variations_are_accepted() {
        let dir = TempDir::new();
        let path = dir.write(
            "faults.csv",
            "\u{feff}# start [ns], end [ns], kind, intensity, parameters\r\n\
             1, 5, imu_dropout, 1, \r\n\
             \r\n\
             # a comment\r\n\
             1, 2, lighting, 0.5, mode=step\r\n",
        );
        let read = read_faults_csv(&path).expect("reads");
        assert_eq!(
            read,
            [
                record(1, 5, "imu_dropout", 1.0, ""),
                record(1, 2, "lighting", 0.5, "mode=step")
            ]
        );
    }

    #[test]
    fn malformed_faults_csv_names_file_line_and_column() {
        let row = "10,20,frame_drop,0.5,";
        let cases: &[(&str, String, usize, usize, &str)] = &[
            (
                "wrong header",
                "#start [ns],stop [ns]\n".to_owned(),
                1,
                13,
                "wrong header",
            ),
            (
                "end not after start",
                format!("{HEADER}{row}\n10,10,frame_drop,0.5,\n"),
                3,
                4,
                "after the row's start",
            ),
            (
                "start decreasing",
                format!("{HEADER}{row}\n9,20,frame_drop,0.5,\n"),
                3,
                1,
                "not before the previous row's",
            ),
            (
                "start not an integer",
                format!("{HEADER}1.5,20,frame_drop,0.5,\n"),
                2,
                1,
                "integer nanoseconds",
            ),
            (
                "end not an integer",
                format!("{HEADER}10,2e9,frame_drop,0.5,\n"),
                2,
                4,
                "field 2 (end [ns])",
            ),
            (
                "intensity too high",
                format!("{HEADER}{row}\n10,20,frame_drop,1.5,\n"),
                3,
                18,
                "intensity in [0, 1]",
            ),
            (
                "intensity NaN",
                format!("{HEADER}10,20,frame_drop,NaN,\n"),
                2,
                18,
                "non-finite",
            ),
            (
                "empty kind",
                format!("{HEADER}10,20,,0.5,\n"),
                2,
                7,
                "field 3 (kind)",
            ),
            (
                "bad kind",
                format!("{HEADER}10,20,Frame Drop,0.5,\n"),
                2,
                7,
                "not a fault kind",
            ),
            (
                "missing parameters column",
                format!("{HEADER}10,20,frame_drop,0.5\n"),
                2,
                21,
                "missing field 5 (parameters)",
            ),
            (
                "extra column",
                format!("{HEADER}10,20,frame_drop,0.5,,x\n"),
                2,
                23,
                "unexpected field 6",
            ),
            (
                "parameter without value",
                format!("{HEADER}10,20,lighting,0.5,mode\n"),
                2,
                20,
                "key=value",
            ),
            (
                "empty parameter value",
                format!("{HEADER}10,20,lighting,0.5,mode=\n"),
                2,
                20,
                "a value is empty",
            ),
            (
                "trailing separator",
                format!("{HEADER}10,20,lighting,0.5,mode=step;\n"),
                2,
                20,
                "key=value",
            ),
        ];
        assert!(cases.len() >= 8);
        let dir = TempDir::new();
        for (what, text, line, column, needle) in cases {
            let path = dir.write("faults.csv", text);
            assert_refused(
                read_faults_csv(&path),
                &path,
                what,
                *line,
                Some(*column),
                needle,
            );
        }
    }

    #[test]
    fn writer_refuses_what_the_reader_would_refuse_naming_the_line() {
        let good = record(0, 10, "frame_drop", 0.5, "");
        let cases = [
            (
                "end not after start",
                record(5, 5, "frame_drop", 0.5, ""),
                "end [ns]",
            ),
            (
                "intensity",
                record(5, 6, "frame_drop", -0.1, ""),
                "intensity",
            ),
            (
                "intensity NaN",
                record(5, 6, "frame_drop", f64::NAN, ""),
                "intensity",
            ),
            ("kind with a comma", record(5, 6, "a,b", 0.5, ""), "kind"),
            (
                "parameters with a comma",
                record(5, 6, "occluder", 0.5, "path_m=0,1"),
                "parameters",
            ),
            (
                "parameters without =",
                record(5, 6, "lighting", 0.5, "mode"),
                "parameters",
            ),
        ];
        let dir = TempDir::new();
        let path = dir.path("faults.csv");
        for (what, bad, key) in cases {
            let err = write_faults_csv(&path, &[good.clone(), bad]).expect_err(what);
            assert_error_at(&err, &path, 3);
            assert!(
                err.to_string().contains(&format!("cannot write {key}")),
                "{what}: {err}"
            );
        }
    }
}
