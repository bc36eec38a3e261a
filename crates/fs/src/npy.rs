//! The `.npy` container of a binary `[C, H, W]` array: the one reader of it, shared by the BEV
//! (frames on disk) and the cost (`cost eval` inputs). It checks the header against the bytes
//! actually in the file before anything is allocated for the array.

/// The magic bytes that open every `.npy` file.
pub const MAGIC: &[u8] = b"\x93NUMPY";

/// The header of an `.npy` array: what its data must hold.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NpyHeader {
    /// The dtype string, e.g. `<f8` or `|u1`.
    pub descr: String,
    /// Whether the data is in Fortran (column-major) order.
    pub fortran_order: bool,
    /// The array's shape.
    pub shape: Vec<usize>,
    /// Where the data starts, in bytes from the start of the file.
    pub data_offset: usize,
}

impl NpyHeader {
    /// Bytes per element, from the digits that end `descr` (`<f8` → 8); `None` for a dtype
    /// without a fixed size.
    pub fn item_size(&self) -> Option<usize> {
        let digits = self.descr.trim_start_matches(|c: char| !c.is_ascii_digit());
        digits.parse().ok().filter(|&n: &usize| n > 0)
    }

    /// Bytes of data the shape claims (`None` on overflow or a dtype without a fixed size).
    pub fn data_bytes(&self) -> Option<u64> {
        self.shape
            .iter()
            .try_fold(self.item_size()? as u64, |acc, &d| {
                acc.checked_mul(d as u64)
            })
    }
}

/// The longest header read before giving up (numpy writes a few hundred bytes).
pub const MAX_HEADER_BYTES: usize = 1 << 16;

/// Parses the header at the start of `bytes` (which may stop anywhere after it); the error is a
/// message naming the offending field.
pub fn parse_header(bytes: &[u8]) -> Result<NpyHeader, String> {
    if bytes.len() < 10 || &bytes[..6] != MAGIC {
        return Err("missing the \\x93NUMPY magic".into());
    }
    let (hlen, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10usize),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        v => return Err(format!("unsupported format version {v}")),
    };
    if hlen > MAX_HEADER_BYTES {
        return Err(format!(
            "header of {hlen} bytes; at most {MAX_HEADER_BYTES} is allowed"
        ));
    }
    let end = start
        .checked_add(hlen)
        .filter(|&e| e <= bytes.len())
        .ok_or("header runs past the end of the file")?;
    let dict = std::str::from_utf8(&bytes[start..end]).map_err(|_| "header is not text")?;
    let descr = dict_value(dict, "descr").ok_or("header has no 'descr'")?;
    let descr = descr.trim_matches(|c| c == '\'' || c == '"').to_string();
    let fortran = dict_value(dict, "fortran_order").ok_or("header has no 'fortran_order'")?;
    let fortran_order = match fortran {
        "False" => false,
        "True" => true,
        other => {
            return Err(format!(
                "'fortran_order' is {other}, expected True or False"
            ));
        }
    };
    let shape = dict_value(dict, "shape").ok_or("header has no 'shape'")?;
    let shape = shape
        .trim_matches(|c| c == '(' || c == ')')
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse::<usize>()
                .map_err(|_| format!("bad 'shape' entry '{s}'"))
        })
        .collect::<Result<_, _>>()?;
    Ok(NpyHeader {
        descr,
        fortran_order,
        shape,
        data_offset: end,
    })
}

/// Parses the bytes of an `.npy` file holding a C-order `[C, H, W]` array of `uint8`/`bool`
/// values that are all 0 or 1: the shape and the array's bytes (borrowed from `bytes`). The
/// error is a message naming the offending header field or element.
pub fn parse_binary_3d(bytes: &[u8]) -> Result<([usize; 3], &[u8]), String> {
    let header = parse_header(bytes)?;
    let descr = header.descr.as_str();
    if !matches!(descr, "|u1" | "u1" | "<u1" | "|b1" | "b1" | "?") {
        return Err(format!(
            "'descr' is {descr}, expected uint8 ('|u1') or bool ('|b1')"
        ));
    }
    if header.fortran_order {
        return Err("'fortran_order' is True; save the array in C order".into());
    }
    let [c, h, w] = header.shape[..] else {
        return Err(format!("'shape' is {:?}, expected [C, H, W]", header.shape));
    };
    if c == 0 || h == 0 || w == 0 {
        return Err(format!(
            "'shape' ({c}, {h}, {w}) has an empty dimension; a BEV frame has at least one \
             channel, row and column"
        ));
    }
    let n = c
        .checked_mul(h)
        .and_then(|x| x.checked_mul(w))
        .ok_or("'shape' overflows")?;
    let data = &bytes[header.data_offset..];
    if data.len() != n {
        return Err(format!(
            "{} data bytes for shape ({c}, {h}, {w}) (expected {n})",
            data.len()
        ));
    }
    if let Some(k) = data.iter().position(|&v| v > 1) {
        return Err(format!(
            "element {k} (channel {}, row {}, column {}) is {}, expected 0 or 1",
            k / (h * w),
            k / w % h,
            k % w,
            data[k]
        ));
    }
    Ok(([c, h, w], data))
}

/// The raw text of `key`'s value in a NPY header dict (up to the next top-level comma or brace).
fn dict_value<'a>(dict: &'a str, key: &str) -> Option<&'a str> {
    let at = dict
        .find(&format!("'{key}'"))
        .or_else(|| dict.find(&format!("\"{key}\"")))?;
    let rest = &dict[at + key.len() + 2..];
    let rest = rest.trim_start().strip_prefix(':')?.trim_start();
    let mut depth = 0;
    for (k, ch) in rest.char_indices() {
        match ch {
            '(' => depth += 1,
            ')' => depth -= 1,
            ',' | '}' if depth == 0 => return Some(rest[..k].trim()),
            _ => {}
        }
    }
    None
}
