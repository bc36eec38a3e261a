//! `.npy` export and import of BEV frames: uint8 0/1, shape `[C, H, W]`, C order.
//!
//! The NPY v1.0 header is written by hand (magic, version, a little-endian header length and a
//! Python-dict header padded to a 64-byte boundary): a dozen lines, lighter than pulling in
//! `ndarray` + `ndarray-npy` for one fixed dtype. NumPy reads the files with `np.load` directly.

use std::io::Write;
use std::path::Path;

use crate::error::{BevError, Result};
use crate::frame::BevFrame;
use crate::fsutil::write_atomic;

use tarmac_fs::npy::MAGIC;

/// The NPY v1.0 header for a C-order array of `descr` with `shape`.
fn header(descr: &str, shape: &[usize]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_txt = if dims.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    };
    let mut dict =
        format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape_txt}, }}");
    // magic (6) + version (2) + length (2) + dict + '\n' must be a multiple of 64.
    let unpadded = MAGIC.len() + 4 + dict.len() + 1;
    dict.push_str(&" ".repeat(unpadded.next_multiple_of(64) - unpadded));
    dict.push('\n');
    let mut out = Vec::with_capacity(10 + dict.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&[1, 0]);
    out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out
}

impl BevFrame {
    /// The frame as the bytes of an `.npy` file (uint8 0/1, shape `[C, H, W]`).
    pub fn to_npy_bytes(&self) -> Vec<u8> {
        let mut out = header("|u1", &[self.channels(), self.height(), self.width()]);
        out.extend_from_slice(&self.to_dense_u8());
        out
    }

    /// Writes the frame to `path` as `.npy` (atomically: temp file + rename).
    pub fn write_npy(&self, path: &Path) -> Result<()> {
        let bytes = self.to_npy_bytes();
        write_atomic(path, |w| {
            w.write_all(&bytes).map_err(|error| BevError::Io {
                path: path.to_path_buf(),
                error,
            })
        })
    }

    /// Reads a frame from an `.npy` file holding a C-order `[C, H, W]` array of `uint8`/`bool`
    /// values that are all 0 or 1 (what [`BevFrame::write_npy`] writes, or NumPy's
    /// `np.save(path, bev.astype(np.uint8))`).
    pub fn read_npy(path: &Path) -> Result<BevFrame> {
        let bytes = tarmac_fs::read_limited(path, tarmac_fs::MAX_INPUT_BYTES).map_err(|error| {
            BevError::Io {
                path: path.to_path_buf(),
                error,
            }
        })?;
        BevFrame::from_npy_bytes(&bytes).map_err(|reason| BevError::Npy {
            path: path.to_path_buf(),
            reason,
        })
    }

    /// Parses `.npy` bytes (see [`BevFrame::read_npy`]); the error is a message naming the
    /// offending header field or element.
    pub fn from_npy_bytes(bytes: &[u8]) -> std::result::Result<BevFrame, String> {
        let ([c, h, w], data) = tarmac_fs::npy::parse_binary_3d(bytes)?;
        BevFrame::from_dense_u8(c, h, w, data).map_err(|e| e.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_is_aligned_and_parsable() {
        let h = header("|u1", &[12, 192, 192]);
        assert_eq!(h.len() % 64, 0);
        let text = std::str::from_utf8(&h[10..]).unwrap();
        assert!(
            text.starts_with("{'descr': '|u1', 'fortran_order': False, 'shape': (12, 192, 192), }")
        );
        assert!(text.ends_with('\n'));
    }

    #[test]
    fn roundtrip_and_rejections() {
        let mut f = BevFrame::new(2, 3, 5);
        f.set(1, 2, 4, true);
        f.set(0, 0, 1, true);
        let bytes = f.to_npy_bytes();
        assert_eq!(BevFrame::from_npy_bytes(&bytes).unwrap(), f);

        let mut bad = bytes.clone();
        let last = bad.len() - 1;
        bad[last] = 7;
        let e = BevFrame::from_npy_bytes(&bad).unwrap_err();
        assert!(e.contains("channel 1, row 2, column 4"), "{e}");
        assert!(BevFrame::from_npy_bytes(&bytes[..bytes.len() - 1]).is_err());
        assert!(BevFrame::from_npy_bytes(b"not numpy").is_err());
        let mut f4 = header("<f4", &[1, 1, 1]);
        f4.extend_from_slice(&1.0f32.to_le_bytes());
        assert!(BevFrame::from_npy_bytes(&f4).unwrap_err().contains("descr"));
        // Found by the `npy` fuzz target: a zero-width frame read, then panicked on writing.
        let empty = header("|u1", &[12, 100_010, 0]);
        let e = BevFrame::from_npy_bytes(&empty).unwrap_err();
        assert!(e.contains("empty dimension"), "{e}");
        assert!(BevFrame::new(2, 3, 0).to_npy_bytes().len() > 10);
    }

    #[test]
    fn write_and_read_file() {
        let dir = std::env::temp_dir().join(format!("tarmac-bev-npy-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("f.npy");
        let mut f = BevFrame::new(12, 192, 192);
        f.set(11, 100, 100, true);
        f.write_npy(&path).unwrap();
        assert_eq!(BevFrame::read_npy(&path).unwrap(), f);
        let e = BevFrame::read_npy(&dir.join("missing.npy")).unwrap_err();
        assert!(e.to_string().contains("missing.npy"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
