//! The one reader and writer behind every text table in [`crate::formats`]
//! (EuRoC `data.csv`, TUM trajectories, `faults.csv`, covariance files,
//! EuRoC-style pose CSVs).
//!
//! It owns what the formats share: reading lines ([`Lines`], LF or CRLF, a
//! UTF-8 byte order mark), blank and `#` comment lines, the header check,
//! splitting on commas or whitespace, line and column tracking for errors,
//! number parsing (timestamps exactly, floats finite, poses), the errors
//! that name a row's field, strictly increasing timestamps, the empty-file
//! check, and on the writing side round-trip float formatting. A format only
//! declares its columns in a [`TableFormat`] (the comma-separated ones with
//! EuRoC's conventions, [`TableFormat::euroc_csv`]) and maps a row's fields
//! to its sample type. The sensor tables follow [`SENSOR_ROWS`]; a table of
//! intervals (`faults.csv`) relaxes them with its own [`RowRules`].

use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::ops::Range;
use std::path::{Path, PathBuf};

use nalgebra::{Quaternion, Translation3, Vector3};

use super::{FormatError, FormatErrorKind};
use crate::lie::{SE3, SO3};

/// A quaternion whose squared norm is within this of 1 is taken as unit and
/// kept bit for bit, so that write-then-read round trips are exact.
const UNIT_NORM_SQUARED_TOLERANCE: f64 = 2e-12;

/// Below this norm a quaternion counts as zero: a unit quaternion written
/// with as few as six decimals (as TUM files are) is never this short, and
/// normalising something this short would amplify its rounding into an
/// arbitrary rotation.
const MIN_QUATERNION_NORM: f64 = 1e-6;

/// How values on a line are separated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Separator {
    /// Commas, with optional whitespace around each value (EuRoC).
    Comma,
    /// Runs of spaces or tabs (TUM).
    Whitespace,
}

/// How the first column holds time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum TimeColumn {
    /// Integer nanoseconds (EuRoC).
    Nanoseconds,
    /// Decimal seconds, converted to nanoseconds exactly (TUM).
    Seconds,
}

impl TimeColumn {
    fn expected(self) -> &'static str {
        match self {
            Self::Nanoseconds => "integer nanoseconds (digits only, no decimal point)",
            Self::Seconds => "decimal seconds within +-9223372036.854775807",
        }
    }
}

/// The comment line naming the columns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct HeaderLine {
    /// Written before the first column name: `"#"` or `"# "`.
    pub(crate) prefix: &'static str,
    /// Written between column names: `","` or `", "`.
    pub(crate) separator: &'static str,
    /// Whether a reader requires it as the first non-blank line (compared
    /// ignoring whitespace); if not, it is an ordinary comment.
    pub(crate) required: bool,
}

/// Everything that distinguishes one text table format from another.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct TableFormat {
    /// Column names, the time column first; errors quote them.
    pub(crate) columns: &'static [&'static str],
    /// Value separator.
    pub(crate) separator: Separator,
    /// Header line.
    pub(crate) header: HeaderLine,
    /// How the first column holds time.
    pub(crate) time: TimeColumn,
    /// Whether rows may carry more columns than declared (ignored on read).
    pub(crate) extra_columns_allowed: bool,
}

/// What a table requires of its rows as a whole, beyond each row's fields.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct RowRules {
    /// Whether the time column must strictly increase from row to row
    /// (otherwise the format checks its own order, if any).
    pub(crate) strictly_increasing_time: bool,
    /// Whether a table needs at least one data row.
    pub(crate) rows_required: bool,
}

/// The rules of the sensor tables: strictly increasing timestamps and at
/// least one row.
pub(crate) const SENSOR_ROWS: RowRules = RowRules {
    strictly_increasing_time: true,
    rows_required: true,
};

impl TableFormat {
    /// An EuRoC `data.csv` table of `columns`: comma-separated, time in
    /// integer nanoseconds first, the header `#name,name,...` required as
    /// the first line, and rows of exactly the declared columns.
    pub(crate) const fn euroc_csv(columns: &'static [&'static str]) -> Self {
        Self {
            columns,
            separator: Separator::Comma,
            header: HeaderLine {
                prefix: "#",
                separator: ",",
                required: true,
            },
            time: TimeColumn::Nanoseconds,
            extra_columns_allowed: false,
        }
    }

    /// This format with the header's column names written joined by
    /// `separator` (EuRoC's ground truth writes `", "`); readers compare
    /// headers ignoring whitespace either way.
    pub(crate) const fn header_joined_by(self, separator: &'static str) -> Self {
        Self {
            header: HeaderLine {
                separator,
                ..self.header
            },
            ..self
        }
    }

    /// This format read as evo reads EuRoC-style CSVs: the header optional
    /// (an ordinary comment where present) and columns after the declared
    /// ones ignored.
    pub(crate) const fn lenient(self) -> Self {
        Self {
            header: HeaderLine {
                required: false,
                ..self.header
            },
            extra_columns_allowed: true,
            ..self
        }
    }

    /// The first `N` of `columns` with the time column renamed `time`: the
    /// columns of a table that begins as another does (an EuRoC pose CSV
    /// begins as the ground truth).
    pub(crate) const fn leading_columns<const N: usize>(
        columns: &[&'static str],
        time: &'static str,
    ) -> [&'static str; N] {
        let mut leading = [time; N];
        let mut index = 1;
        while index < N {
            leading[index] = columns[index];
            index += 1;
        }
        leading
    }

    fn header_text(&self) -> String {
        format!(
            "{}{}",
            self.header.prefix,
            self.columns.join(self.header.separator)
        )
    }
}

/// One data row being parsed; its field accessors return errors that name
/// the file, line, character column, field and column name.
pub(crate) struct Row<'a> {
    path: &'a Path,
    line: usize,
    text: &'a str,
    /// Byte ranges of the fields within `text`, whitespace trimmed. Once the
    /// row passed its field-count check, every declared column has one.
    fields: &'a [Range<usize>],
    format: &'a TableFormat,
}

impl Row<'_> {
    fn field(&self, index: usize) -> &str {
        &self.text[self.fields[index].clone()]
    }

    /// An error located at field `index` (0-based) of this row.
    pub(crate) fn error_at(&self, index: usize, kind: FormatErrorKind) -> FormatError {
        let byte = self.fields.get(index).map_or(self.text.len(), |f| f.start);
        FormatError::new(
            self.path,
            Some(self.line),
            Some(char_column(self.text, byte)),
            kind,
        )
    }

    fn check_field_count(&self) -> Result<(), FormatError> {
        let required = self.format.columns.len();
        let found = self.fields.len();
        if found < required {
            return Err(self.error_at(
                found,
                FormatErrorKind::MissingColumn {
                    field: found + 1,
                    name: self.format.columns[found],
                    required,
                    found,
                },
            ));
        }
        if found > required && !self.format.extra_columns_allowed {
            return Err(self.error_at(
                required,
                FormatErrorKind::ExtraColumn {
                    field: required + 1,
                    expected: required,
                },
            ));
        }
        Ok(())
    }

    fn timestamp_ns(&self) -> Result<i64, FormatError> {
        match self.format.time {
            TimeColumn::Nanoseconds => self.nanoseconds(0),
            TimeColumn::Seconds => {
                parse_seconds_ns(self.field(0)).ok_or_else(|| self.bad_time(0, TimeColumn::Seconds))
            }
        }
    }

    /// The integer nanoseconds in field `index` (0-based).
    pub(crate) fn nanoseconds(&self, index: usize) -> Result<i64, FormatError> {
        self.field(index)
            .parse::<i64>()
            .map_err(|_| self.bad_time(index, TimeColumn::Nanoseconds))
    }

    fn bad_time(&self, index: usize, time: TimeColumn) -> FormatError {
        self.bad_number(index, time.expected())
    }

    /// An error at field `index` (0-based): its text is not a number of the
    /// kind the column holds (`expected`, e.g. "an intensity in [0, 1]").
    pub(crate) fn bad_number(&self, index: usize, expected: &'static str) -> FormatError {
        self.error_at(
            index,
            FormatErrorKind::BadNumber {
                field: index + 1,
                name: self.format.columns[index],
                text: self.field(index).to_owned(),
                expected,
            },
        )
    }

    /// An error at field `index` (0-based): its text is refused for
    /// `reason`.
    pub(crate) fn bad_text(&self, index: usize, reason: &'static str) -> FormatError {
        self.error_at(
            index,
            FormatErrorKind::BadText {
                field: index + 1,
                name: self.format.columns[index],
                text: self.field(index).to_owned(),
                reason,
            },
        )
    }

    /// The finite `f64` in field `index` (0-based).
    pub(crate) fn number(&self, index: usize) -> Result<f64, FormatError> {
        let text = self.field(index);
        let value = text
            .parse::<f64>()
            .map_err(|_| self.bad_number(index, "a decimal number"))?;
        if !value.is_finite() {
            return Err(self.error_at(
                index,
                FormatErrorKind::NotFinite {
                    field: index + 1,
                    name: self.format.columns[index],
                    text: text.to_owned(),
                },
            ));
        }
        Ok(value)
    }

    /// The vector in fields `first..first + 3` (0-based), x y z.
    pub(crate) fn vector3(&self, first: usize) -> Result<Vector3<f64>, FormatError> {
        Ok(Vector3::new(
            self.number(first)?,
            self.number(first + 1)?,
            self.number(first + 2)?,
        ))
    }

    /// The rotation in the fields at `[w, x, y, z]` (0-based indices, in
    /// whatever order the file stores them). Normalised, except that a
    /// quaternion already unit to about 1e-12 is kept bit for bit.
    pub(crate) fn unit_quaternion(&self, [w, x, y, z]: [usize; 4]) -> Result<SO3, FormatError> {
        let q = Quaternion::new(
            self.number(w)?,
            self.number(x)?,
            self.number(y)?,
            self.number(z)?,
        );
        if (q.norm_squared() - 1.0).abs() <= UNIT_NORM_SQUARED_TOLERANCE {
            return Ok(SO3::new_unchecked(q));
        }
        // Scale first so that neither the norm nor its square overflows.
        let scale = q.coords.amax();
        let norm = if scale > 0.0 {
            (q / scale).norm() * scale
        } else {
            0.0
        };
        if norm < MIN_QUATERNION_NORM {
            let first = w.min(x).min(y).min(z);
            return Err(self.error_at(
                first,
                FormatErrorKind::ZeroQuaternion {
                    first_field: first + 1,
                    name: self.format.columns[first],
                    norm,
                },
            ));
        }
        Ok(SO3::new_normalize(q / scale))
    }

    /// The pose `world_from_body` whose translation is in fields
    /// `translation..translation + 3` (0-based, x y z, m) and whose rotation
    /// is the quaternion at `[w, x, y, z]` (see [`Self::unit_quaternion`]).
    pub(crate) fn pose(
        &self,
        translation: usize,
        quaternion: [usize; 4],
    ) -> Result<SE3, FormatError> {
        let translation = Translation3::from(self.vector3(translation)?);
        Ok(SE3::from_parts(
            translation,
            self.unit_quaternion(quaternion)?,
        ))
    }

    /// The text in field `index` (0-based), which may be empty.
    pub(crate) fn optional_text(&self, index: usize) -> &str {
        self.field(index)
    }

    /// The non-empty text in field `index` (0-based).
    pub(crate) fn text(&self, index: usize) -> Result<&str, FormatError> {
        let text = self.field(index);
        if text.is_empty() {
            return Err(self.bad_text(index, "expected a non-empty value"));
        }
        Ok(text)
    }
}

/// Reads every data row of the table at `path`, in order, checking the
/// header, field counts and strictly increasing timestamps, and mapping each
/// row with `parse_row(timestamp_ns, row)`. A table without rows is an error.
pub(crate) fn read_table<T>(
    path: &Path,
    format: &TableFormat,
    parse_row: impl FnMut(i64, &Row<'_>) -> Result<T, FormatError>,
) -> Result<Vec<T>, FormatError> {
    read_table_with(path, format, SENSOR_ROWS, parse_row)
}

/// [`read_table`] under the given row rules.
pub(crate) fn read_table_with<T>(
    path: &Path,
    format: &TableFormat,
    rules: RowRules,
    mut parse_row: impl FnMut(i64, &Row<'_>) -> Result<T, FormatError>,
) -> Result<Vec<T>, FormatError> {
    let mut lines = Lines::open(path)?;
    let mut fields = Vec::new();
    let mut header_pending = format.header.required;
    let mut previous_ns: Option<i64> = None;
    let mut rows = Vec::new();
    while let Some((line, bytes)) = lines.next_line()? {
        let text = std::str::from_utf8(bytes).map_err(|e| {
            // Located at the first invalid byte, counted in characters.
            let valid = std::str::from_utf8(&bytes[..e.valid_up_to()]).unwrap_or_default();
            FormatError::new(
                path,
                Some(line),
                Some(valid.chars().count() + 1),
                FormatErrorKind::NotUtf8,
            )
        })?;
        let trimmed = text.trim();
        if trimmed.is_empty() {
            continue;
        }
        if header_pending {
            check_header(path, line, text, format)?;
            header_pending = false;
            continue;
        }
        if trimmed.starts_with('#') {
            continue;
        }
        split_fields(text, format.separator, &mut fields);
        let row = Row {
            path,
            line,
            text,
            fields: &fields,
            format,
        };
        row.check_field_count()?;
        let timestamp_ns = row.timestamp_ns()?;
        if let Some(previous_ns) = previous_ns
            && rules.strictly_increasing_time
            && timestamp_ns <= previous_ns
        {
            return Err(row.error_at(
                0,
                FormatErrorKind::TimeNotIncreasing {
                    previous_ns,
                    timestamp_ns,
                },
            ));
        }
        previous_ns = Some(timestamp_ns);
        rows.push(parse_row(timestamp_ns, &row)?);
    }
    if header_pending {
        return Err(lines.end_of_file_error(FormatErrorKind::WrongHeader {
            expected: format.header_text(),
            found: None,
        }));
    }
    if rules.rows_required && rows.is_empty() {
        return Err(lines.end_of_file_error(FormatErrorKind::NoRows));
    }
    Ok(rows)
}

/// The lines of a text file, one at a time with their 1-based numbers:
/// what every reader of [`crate::formats`] that goes line by line shares.
pub(crate) struct Lines<'a> {
    path: &'a Path,
    reader: BufReader<File>,
    bytes: Vec<u8>,
    /// The number of the line last read; 0 before the first.
    line: usize,
}

impl<'a> Lines<'a> {
    /// Opens the file at `path`.
    pub(crate) fn open(path: &'a Path) -> Result<Self, FormatError> {
        let file = File::open(path).map_err(|e| FormatError::io(path, "open", e))?;
        Ok(Self {
            path,
            reader: BufReader::new(file),
            bytes: Vec::new(),
            line: 0,
        })
    }

    /// The next line's 1-based number and bytes, without its line ending
    /// (LF or CRLF) and, on the first line, without a UTF-8 byte order
    /// mark; `None` at the end of the file.
    pub(crate) fn next_line(&mut self) -> Result<Option<(usize, &[u8])>, FormatError> {
        self.bytes.clear();
        let read = self
            .reader
            .read_until(b'\n', &mut self.bytes)
            .map_err(|e| FormatError::io(self.path, "read", e))?;
        if read == 0 {
            return Ok(None);
        }
        self.line += 1;
        let mut bytes = self.bytes.strip_suffix(b"\n").unwrap_or(&self.bytes);
        bytes = bytes.strip_suffix(b"\r").unwrap_or(bytes);
        if self.line == 1 {
            bytes = bytes.strip_prefix("\u{feff}".as_bytes()).unwrap_or(bytes);
        }
        Ok(Some((self.line, bytes)))
    }

    /// An error placed on the line after the last one: what the file lacks
    /// when it ends (a header, data rows).
    pub(crate) fn end_of_file_error(&self, kind: FormatErrorKind) -> FormatError {
        FormatError::new(self.path, Some(self.line + 1), None, kind)
    }
}

fn check_header(
    path: &Path,
    line: usize,
    text: &str,
    format: &TableFormat,
) -> Result<(), FormatError> {
    match header_mismatch(text, format) {
        None => Ok(()),
        Some(byte) => Err(FormatError::new(
            path,
            Some(line),
            Some(char_column(text, byte)),
            FormatErrorKind::WrongHeader {
                expected: format.header_text(),
                found: Some(text.to_owned()),
            },
        )),
    }
}

/// Where (byte offset) `text` first departs from the header of `format`,
/// comparing column names ignoring whitespace; `None` if it matches.
fn header_mismatch(text: &str, format: &TableFormat) -> Option<usize> {
    let Some(hash) = text.find('#').filter(|&i| text[..i].trim().is_empty()) else {
        return Some(0);
    };
    let body_start = hash + 1;
    let body = &text[body_start..];
    let mut names = Vec::new();
    split_fields(body, format.separator, &mut names);
    for (index, expected) in format.columns.iter().enumerate() {
        match names.get(index) {
            Some(name) if same_ignoring_whitespace(&body[name.clone()], expected) => {}
            Some(name) => return Some(body_start + name.start),
            None => return Some(text.len()),
        }
    }
    names
        .get(format.columns.len())
        .map(|extra| body_start + extra.start)
}

fn same_ignoring_whitespace(a: &str, b: &str) -> bool {
    let a = a.chars().filter(|c| !c.is_whitespace());
    let b = b.chars().filter(|c| !c.is_whitespace());
    a.eq(b)
}

/// Fills `fields` with the byte ranges of the values in `text`, each trimmed
/// of surrounding whitespace.
fn split_fields(text: &str, separator: Separator, fields: &mut Vec<Range<usize>>) {
    fields.clear();
    match separator {
        Separator::Comma => {
            let mut start = 0;
            for piece in text.split(',') {
                let value_start = start + (piece.len() - piece.trim_start().len());
                fields.push(value_start..value_start + piece.trim().len());
                start += piece.len() + 1;
            }
        }
        Separator::Whitespace => {
            let mut value_start = None;
            for (i, c) in text.char_indices() {
                if c.is_whitespace() {
                    if let Some(start) = value_start.take() {
                        fields.push(start..i);
                    }
                } else if value_start.is_none() {
                    value_start = Some(i);
                }
            }
            if let Some(start) = value_start {
                fields.push(start..text.len());
            }
        }
    }
}

/// The 1-based character column of byte offset `byte` in `text`.
fn char_column(text: &str, byte: usize) -> usize {
    text[..byte].chars().count() + 1
}

/// Parses decimal seconds (`[+-]digits[.digits][(e|E)[+-]digits]`) into
/// nanoseconds exactly, without going through `f64`: the decimal point is
/// shifted by nine places on the digit string, and digits beyond the
/// nanosecond are rounded to nearest, ties away from zero. `None` if the text
/// is not such a number or the time does not fit in `i64` nanoseconds.
pub(crate) fn parse_seconds_ns(text: &str) -> Option<i64> {
    let (negative, unsigned) = match text.as_bytes().first()? {
        b'-' => (true, &text[1..]),
        b'+' => (false, &text[1..]),
        _ => (false, text),
    };
    let (mantissa, exponent) = match unsigned.split_once(['e', 'E']) {
        Some((mantissa, exponent)) => (mantissa, exponent.parse::<i64>().ok()?),
        None => (unsigned, 0),
    };
    let (whole, fraction) = mantissa.split_once('.').unwrap_or((mantissa, ""));
    let all_digits = |s: &str| s.bytes().all(|b| b.is_ascii_digit());
    if (whole.is_empty() && fraction.is_empty()) || !all_digits(whole) || !all_digits(fraction) {
        return None;
    }
    let digits: Vec<u8> = whole
        .bytes()
        .chain(fraction.bytes())
        .map(|b| b - b'0')
        .collect();
    // value_ns = digits * 10^shift
    let fraction_len = i64::try_from(fraction.len()).ok()?;
    let shift = exponent.checked_add(9)?.checked_sub(fraction_len)?;
    let magnitude = scale_digits(&digits, shift)?;
    if negative {
        0i128.checked_sub_unsigned(magnitude)?.try_into().ok()
    } else {
        magnitude.try_into().ok()
    }
}

/// `digits * 10^shift`, rounded to an integer (nearest, ties away from zero);
/// `None` on overflow of `u128`.
fn scale_digits(digits: &[u8], shift: i64) -> Option<u128> {
    let accumulate = |digits: &[u8]| {
        digits.iter().try_fold(0u128, |acc, &d| {
            acc.checked_mul(10)?.checked_add(u128::from(d))
        })
    };
    if shift >= 0 {
        let value = accumulate(digits)?;
        if value == 0 {
            return Some(0);
        }
        let shift = u32::try_from(shift).ok()?;
        return value.checked_mul(10u128.checked_pow(shift)?);
    }
    let dropped = usize::try_from(shift.unsigned_abs()).ok()?;
    if dropped > digits.len() {
        // Even the first dropped digit is an implicit leading zero.
        return Some(0);
    }
    let kept = digits.len() - dropped;
    let value = accumulate(&digits[..kept])?;
    if digits[kept] >= 5 {
        value.checked_add(1)
    } else {
        Some(value)
    }
}

/// `timestamp_ns` as decimal seconds with exactly nine fractional digits,
/// the inverse of [`parse_seconds_ns`]: `-1` gives `-0.000000001`.
pub(crate) fn format_seconds_ns(timestamp_ns: i64) -> String {
    let sign = if timestamp_ns < 0 { "-" } else { "" };
    let magnitude = timestamp_ns.unsigned_abs();
    format!(
        "{sign}{}.{:09}",
        magnitude / 1_000_000_000,
        magnitude % 1_000_000_000
    )
}

/// One value of a row to write, after the timestamp.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Cell<'a> {
    /// A finite number, written in Rust's shortest round-trip form.
    Number(f64),
    /// An integer (nanoseconds), written as digits.
    Integer(i64),
    /// A text value such as an image file name.
    Text(&'a str),
    /// A text value that may be empty.
    OptionalText(&'a str),
}

/// Pushes every one of `rows` through the streaming `writer` (a format
/// writer's `create` result) with `push`, then `finish`es it: the body of
/// each format's whole-slice `write_*` function.
pub(crate) fn write_rows<W, R>(
    writer: Result<W, FormatError>,
    rows: impl IntoIterator<Item = R>,
    mut push: impl FnMut(&mut W, R) -> Result<(), FormatError>,
    finish: impl FnOnce(W) -> Result<(), FormatError>,
) -> Result<(), FormatError> {
    let mut writer = writer?;
    for row in rows {
        push(&mut writer, row)?;
    }
    finish(writer)
}

/// Streams rows of a [`TableFormat`] to a file: header first, then one row
/// per [`TableWriter::push`], refusing anything the reader would refuse.
pub(crate) struct TableWriter {
    path: PathBuf,
    out: BufWriter<File>,
    format: &'static TableFormat,
    rules: RowRules,
    /// Lines written so far, header included.
    lines: usize,
    previous_ns: Option<i64>,
}

impl TableWriter {
    /// Creates (or truncates) the file at `path` and writes the header.
    pub(crate) fn create(path: &Path, format: &'static TableFormat) -> Result<Self, FormatError> {
        Self::create_with(path, format, SENSOR_ROWS)
    }

    /// [`TableWriter::create`] under the given row rules.
    pub(crate) fn create_with(
        path: &Path,
        format: &'static TableFormat,
        rules: RowRules,
    ) -> Result<Self, FormatError> {
        let file = File::create(path).map_err(|e| FormatError::io(path, "create", e))?;
        let mut writer = Self {
            path: path.to_owned(),
            out: BufWriter::new(file),
            format,
            rules,
            lines: 0,
            previous_ns: None,
        };
        let header = format.header_text();
        writer.write_line(|out| writeln!(out, "{header}"))?;
        Ok(writer)
    }

    /// Appends one row; `cells` are the values after the timestamp, one per
    /// remaining column. Nothing is written if the row is refused.
    pub(crate) fn push(
        &mut self,
        timestamp_ns: i64,
        cells: &[Cell<'_>],
    ) -> Result<(), FormatError> {
        debug_assert_eq!(cells.len() + 1, self.format.columns.len());
        if let Some(previous_ns) = self.previous_ns
            && self.rules.strictly_increasing_time
            && timestamp_ns <= previous_ns
        {
            return Err(self.error(FormatErrorKind::TimeNotIncreasing {
                previous_ns,
                timestamp_ns,
            }));
        }
        for (index, cell) in cells.iter().enumerate() {
            self.check_cell(index + 1, cell)?;
        }
        let format = self.format;
        self.write_line(|out| {
            match format.time {
                TimeColumn::Nanoseconds => write!(out, "{timestamp_ns}")?,
                TimeColumn::Seconds => write!(out, "{}", format_seconds_ns(timestamp_ns))?,
            }
            let separator = match format.separator {
                Separator::Comma => ",",
                Separator::Whitespace => " ",
            };
            let mut digits = ryu::Buffer::new();
            for cell in cells {
                match cell {
                    // Shortest round-trip form (ryu: what `{:?}` prints, a
                    // few times faster); `check_cell` has refused non-finite values.
                    Cell::Number(value) => {
                        write!(out, "{separator}{}", digits.format_finite(*value))?
                    }
                    Cell::Integer(value) => write!(out, "{separator}{value}")?,
                    Cell::Text(text) | Cell::OptionalText(text) => {
                        write!(out, "{separator}{text}")?
                    }
                }
            }
            writeln!(out)
        })?;
        self.previous_ns = Some(timestamp_ns);
        Ok(())
    }

    /// Flushes the file. A table without rows is refused where the rules
    /// require rows, as the reader refuses it.
    pub(crate) fn finish(mut self) -> Result<(), FormatError> {
        if self.rules.rows_required && self.previous_ns.is_none() {
            return Err(self.error(FormatErrorKind::NoRows));
        }
        self.out
            .flush()
            .map_err(|e| FormatError::io(&self.path, "write", e))
    }

    fn check_cell(&self, index: usize, cell: &Cell<'_>) -> Result<(), FormatError> {
        let name = self.format.columns[index];
        match *cell {
            Cell::Number(value) if !value.is_finite() => {
                Err(self.error(FormatErrorKind::NotFinite {
                    field: index + 1,
                    name,
                    text: format!("{value:?}"),
                }))
            }
            Cell::Number(_) | Cell::Integer(_) | Cell::OptionalText("") => Ok(()),
            Cell::Text(text) | Cell::OptionalText(text) => {
                match text_problem(text, self.format.separator) {
                    Some(reason) => Err(self.error(FormatErrorKind::BadText {
                        field: index + 1,
                        name,
                        text: text.to_owned(),
                        reason,
                    })),
                    None => Ok(()),
                }
            }
        }
    }

    /// An error about the line about to be written, for a format that
    /// refuses a row for reasons of its own.
    pub(crate) fn error(&self, kind: FormatErrorKind) -> FormatError {
        FormatError::new(&self.path, Some(self.lines + 1), None, kind)
    }

    fn write_line(
        &mut self,
        write: impl FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
    ) -> Result<(), FormatError> {
        write(&mut self.out).map_err(|e| FormatError::io(&self.path, "write", e))?;
        self.lines += 1;
        Ok(())
    }
}

/// Why `text` cannot be a value of a table separated by `separator` and read
/// back unchanged, if it cannot.
fn text_problem(text: &str, separator: Separator) -> Option<&'static str> {
    if text.is_empty() {
        Some("expected a non-empty value")
    } else if text.trim() != text {
        Some("leading or trailing whitespace would be trimmed on reading")
    } else if text.chars().any(char::is_control) {
        Some("control characters (line breaks, tabs) are not allowed")
    } else if separator == Separator::Comma && text.contains(',') {
        Some("a comma would split the value on reading")
    } else if separator == Separator::Whitespace && text.contains(char::is_whitespace) {
        Some("whitespace would split the value on reading")
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seconds_parse_exactly_into_nanoseconds() {
        let cases = [
            ("1403636580.83856", Some(1_403_636_580_838_560_000)),
            ("1598870181.88321", Some(1_598_870_181_883_210_000)),
            ("0", Some(0)),
            ("-0.0", Some(0)),
            ("+3", Some(3_000_000_000)),
            (".5", Some(500_000_000)),
            ("5.", Some(5_000_000_000)),
            ("1.000000001", Some(1_000_000_001)),
            ("-1.5", Some(-1_500_000_000)),
            ("-0.5", Some(-500_000_000)),
            ("0001.25", Some(1_250_000_000)),
            ("1e9", Some(1_000_000_000_000_000_000)),
            ("1.5E-9", Some(2)),
            ("2.5e-3", Some(2_500_000)),
            ("1.403636580838555648e+09", Some(1_403_636_580_838_555_648)),
            ("9223372036.854775807", Some(i64::MAX)),
            ("-9223372036.854775808", Some(i64::MIN)),
            ("9223372036.854775808", None),
            ("1e300", None),
            ("0e999999", Some(0)),
            ("1e-999999", Some(0)),
            ("", None),
            ("-", None),
            (".", None),
            ("1.2.3", None),
            ("1e", None),
            ("--1", None),
            ("nan", None),
            ("inf", None),
            (" 1", None),
            ("1_000", None),
        ];
        for (text, expected) in cases {
            assert_eq!(parse_seconds_ns(text), expected, "{text:?}");
        }
    }

    #[test]
    fn seconds_beyond_the_nanosecond_round_to_nearest_ties_away_from_zero() {
        let cases = [
            ("1.9999999994", 1_999_999_999),
            ("1.9999999995", 2_000_000_000),
            ("0.0000000005", 1),
            ("0.00000000049999", 0),
            ("-0.0000000005", -1),
            ("-0.0000000004", 0),
            (
                "0.123456789499999999999999999999999999999999999",
                123_456_789,
            ),
        ];
        for (text, expected) in cases {
            assert_eq!(parse_seconds_ns(text), Some(expected), "{text:?}");
        }
    }

    #[test]
    fn seconds_format_with_nine_digits_and_parse_back() {
        let cases = [
            (0, "0.000000000"),
            (1, "0.000000001"),
            (-1, "-0.000000001"),
            (-1_500_000_000, "-1.500000000"),
            (1_403_636_580_838_560_000, "1403636580.838560000"),
            (i64::MAX, "9223372036.854775807"),
            (i64::MIN, "-9223372036.854775808"),
        ];
        for (timestamp_ns, text) in cases {
            assert_eq!(format_seconds_ns(timestamp_ns), text);
            assert_eq!(parse_seconds_ns(text), Some(timestamp_ns));
        }
    }

    #[test]
    fn fields_split_with_byte_ranges_trimmed() {
        let mut fields = Vec::new();
        let text = "1, 2.5 ,,x";
        split_fields(text, Separator::Comma, &mut fields);
        let values: Vec<&str> = fields.iter().map(|r| &text[r.clone()]).collect();
        assert_eq!(values, ["1", "2.5", "", "x"]);
        let text = "  a\tbb   c ";
        split_fields(text, Separator::Whitespace, &mut fields);
        let values: Vec<&str> = fields.iter().map(|r| &text[r.clone()]).collect();
        assert_eq!(values, ["a", "bb", "c"]);
        assert_eq!(fields[1].start, 4);
    }

    #[test]
    fn text_values_that_would_not_read_back_are_named() {
        assert_eq!(
            text_problem("1403636579763555584.png", Separator::Comma),
            None
        );
        for bad in ["", " a.png", "a.png ", "a,b.png", "a\nb.png", "a\tb"] {
            assert!(text_problem(bad, Separator::Comma).is_some(), "{bad:?}");
        }
        assert!(text_problem("a b", Separator::Whitespace).is_some());
    }
}
