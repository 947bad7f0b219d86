//! JSON objects from the rows of a table, a block of rows per call: the recording's per-tick
//! messages (`knee_ctl.recording.channels`), whose fields Python describes once as columns of
//! the table. Floats are written in their shortest form that reads back exactly (as msgspec
//! does), so every reader gets the same values as from the Python encoder.

use std::io::Write;

/// How one field's value is made from its columns.
#[derive(Debug, Clone, PartialEq)]
enum Kind {
    /// One column, truncated to an integer (as numpy's `astype(int64)`).
    Int,
    /// One column times the field's scale.
    Float,
    /// An array of the columns, each truncated to an integer.
    Ints,
    /// An array of the columns.
    Floats,
    /// A 3 × 3 array, row-major, of 9 columns.
    Mat3,
    /// Whether the column (an integer) has any of the mask's bits.
    Bit(i64),
    /// The column's integer as a name from the list (`unknown(i)` past its end).
    Name(Vec<String>),
}

/// One field of the object: its key, already written as `"key":`, and where its value comes from.
#[derive(Debug, Clone)]
pub struct Field {
    key: Vec<u8>,
    kind: Kind,
    cols: Vec<usize>,
    scale: f64,
}

/// A field as Python gives it: key, kind (`int`, `float`, `ints`, `floats`, `mat3`, `bit`,
/// `name`), columns, the bit mask (`bit`), the scale (`float`), the names (`name`).
pub type FieldSpec = (String, String, Vec<usize>, i64, f64, Vec<String>);

/// The fields of `spec` for a table of `ncols` columns, or a line naming the field at fault.
pub fn fields(spec: Vec<FieldSpec>, ncols: usize) -> Result<Vec<Field>, String> {
    spec.into_iter()
        .map(|(key, kind, cols, mask, scale, names)| {
            let kind = match kind.as_str() {
                "int" => Kind::Int,
                "float" => Kind::Float,
                "ints" => Kind::Ints,
                "floats" => Kind::Floats,
                "mat3" => Kind::Mat3,
                "bit" => Kind::Bit(mask),
                "name" => Kind::Name(names),
                other => return Err(format!("field {key:?}: unknown kind {other:?} (int, float, ints, floats, mat3, bit or name)")),
            };
            let want = match kind {
                Kind::Int | Kind::Float | Kind::Bit(_) | Kind::Name(_) => Some(1),
                Kind::Mat3 => Some(9),
                Kind::Ints | Kind::Floats => None,
            };
            if want.is_some_and(|n| cols.len() != n) {
                return Err(format!("field {key:?}: {} columns given, its kind takes {}", cols.len(), want.unwrap_or(0)));
            }
            if let Some(c) = cols.iter().find(|&&c| c >= ncols) {
                return Err(format!("field {key:?}: column {c} past the table's {ncols}"));
            }
            let mut k = serde_json::to_vec(&key).map_err(|e| e.to_string())?;
            k.push(b':');
            Ok(Field { key: k, kind, cols, scale })
        })
        .collect()
}

fn float(out: &mut Vec<u8>, x: f64) {
    if x.is_finite() {
        out.extend_from_slice(zmij::Buffer::new().format_finite(x).as_bytes());
    } else {
        out.extend_from_slice(b"null"); // JSON has none (the caller refuses those first)
    }
}

fn int(out: &mut Vec<u8>, x: f64) {
    #[allow(clippy::cast_possible_truncation)] // the integer columns hold integers; as numpy's astype
    let i = x as i64;
    out.extend_from_slice(itoa::Buffer::new().format(i).as_bytes());
}

fn array(out: &mut Vec<u8>, row: &[f64], cols: &[usize], each: fn(&mut Vec<u8>, f64)) {
    out.push(b'[');
    for (n, &c) in cols.iter().enumerate() {
        if n > 0 {
            out.push(b',');
        }
        each(out, row[c]);
    }
    out.push(b']');
}

/// Appends one row's object to `out`.
pub fn encode(out: &mut Vec<u8>, row: &[f64], fields: &[Field]) {
    out.push(b'{');
    for (n, f) in fields.iter().enumerate() {
        if n > 0 {
            out.push(b',');
        }
        out.extend_from_slice(&f.key);
        match &f.kind {
            Kind::Int => int(out, row[f.cols[0]]),
            Kind::Float => float(out, row[f.cols[0]] * f.scale),
            Kind::Ints => array(out, row, &f.cols, int),
            Kind::Floats => array(out, row, &f.cols, float),
            Kind::Mat3 => {
                out.push(b'[');
                for (r, three) in f.cols.chunks(3).enumerate() {
                    if r > 0 {
                        out.push(b',');
                    }
                    array(out, row, three, float);
                }
                out.push(b']');
            }
            #[allow(clippy::cast_possible_truncation)]
            Kind::Bit(mask) => out.extend_from_slice(if (row[f.cols[0]] as i64) & mask != 0 { b"true" } else { b"false" }),
            Kind::Name(names) => {
                #[allow(clippy::cast_possible_truncation)]
                let i = row[f.cols[0]] as i64;
                match usize::try_from(i).ok().and_then(|i| names.get(i)) {
                    Some(name) => {
                        let _ = serde_json::to_writer(&mut *out, name);
                    }
                    None => {
                        let _ = write!(out, "\"unknown({i})\"");
                    }
                }
            }
        }
    }
    out.push(b'}');
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(key: &str, kind: &str, cols: &[usize]) -> FieldSpec {
        (key.into(), kind.into(), cols.to_vec(), 2, 1e3, vec!["none".into(), "stop".into()])
    }

    #[test]
    fn writes_every_kind_as_json() {
        let f = fields(
            vec![
                spec("i", "int", &[0]),
                spec("f", "float", &[1]),
                spec("v", "floats", &[1, 2]),
                spec("n", "ints", &[0, 3]),
                spec("b", "bit", &[3]),
                spec("s", "name", &[0]),
                spec("u", "name", &[3]),
            ],
            4,
        )
        .unwrap();
        let mut out = Vec::new();
        encode(&mut out, &[1.0, 0.1, 1e-5, 7.9], &f);
        let text = String::from_utf8(out).unwrap();
        assert_eq!(text, r#"{"i":1,"f":100.0,"v":[0.1,0.00001],"n":[1,7],"b":true,"s":"stop","u":"unknown(7)"}"#);
        let back: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(back["v"][1].as_f64(), Some(1e-5));
    }

    #[test]
    fn a_matrix_is_three_rows_of_three() {
        let f = fields(vec![spec("m", "mat3", &[0, 1, 2, 3, 4, 5, 6, 7, 8])], 9).unwrap();
        let mut out = Vec::new();
        encode(&mut out, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.5], &f);
        assert_eq!(String::from_utf8(out).unwrap(), r#"{"m":[[1.0,2.0,3.0],[4.0,5.0,6.0],[7.0,8.0,9.5]]}"#);
    }

    #[test]
    fn a_bad_field_is_named() {
        assert!(fields(vec![spec("x", "int", &[5])], 4).unwrap_err().contains("\"x\": column 5"));
        assert!(fields(vec![spec("y", "mat3", &[0])], 4).unwrap_err().contains("\"y\": 1 columns"));
        assert!(fields(vec![spec("z", "text", &[0])], 4).unwrap_err().contains("unknown kind"));
    }

    #[test]
    fn floats_read_back_exactly() {
        let f = fields(vec![spec("f", "floats", &[0])], 1).unwrap();
        for x in [0.1, 1.0 / 3.0, -2.5e-300, 6.02e23, f64::MIN_POSITIVE, 123_456_789.123_456_78] {
            let mut out = Vec::new();
            encode(&mut out, &[x], &f);
            let back: serde_json::Value = serde_json::from_slice(&out).unwrap();
            assert_eq!(back["f"][0].as_f64(), Some(x));
        }
    }
}
