//! Opening the `.npz` archives of datasets and caches with every array's header checked first.
//!
//! ndarray-npy allocates an array from the shape its `.npy` header claims before it reads the
//! data, so a small archive whose header says `(1e6, 1e6)` ended in "memory allocation of …
//! bytes failed" (an abort). [`open`] reads each member's header and refuses one whose shape
//! needs more bytes than the member holds, or a member larger than [`MAX_NPZ_ARRAY_BYTES`] or
//! the machine's memory, naming the file, the array and both sizes.

use std::fs::File;
use std::io::{BufReader, Read, Seek};
use std::path::Path;

use ndarray_npy::NpzReader;
use tarmac_fs::npy::{MAX_HEADER_BYTES, parse_header};

use crate::error::{LearnError, Result};

/// The largest array an `.npz` member may hold once decompressed (4 GiB).
pub const MAX_NPZ_ARRAY_BYTES: u64 = 4 << 30;

/// Opens `path` for ndarray-npy after checking every member's header against the member's size.
pub(crate) fn open(path: &Path) -> Result<NpzReader<BufReader<File>>> {
    let error = |what: String, message: String| LearnError::NpzRead {
        path: path.to_path_buf(),
        what,
        message,
    };
    let file = File::open(path).map_err(|e| LearnError::io(path, e))?;
    let limit = MAX_NPZ_ARRAY_BYTES.min(crate::limits::machine_memory_bytes());
    let mut reader = check_members(BufReader::new(file), limit)
        .map_err(|(what, message)| error(what, message))?;
    reader.rewind().map_err(|e| LearnError::io(path, e))?;
    NpzReader::new(reader).map_err(|e| error("npz archive".into(), e.to_string()))
}

/// Checks each member of the archive in `reader`; on success gives the reader back. The error is
/// (what, message): the archive or ``npz array `NAME` `` and the cause.
fn check_members<R: Read + Seek>(
    reader: R,
    limit: u64,
) -> std::result::Result<R, (String, String)> {
    let archive_error = |e: zip::result::ZipError| ("npz archive".to_string(), e.to_string());
    let mut zip = zip::ZipArchive::new(reader).map_err(archive_error)?;
    for i in 0..zip.len() {
        let member = zip.by_index(i).map_err(archive_error)?;
        let what = format!(
            "npz array `{}`",
            member.name().strip_suffix(".npy").unwrap_or(member.name())
        );
        let held = member.size();
        if held > limit {
            return Err((
                what,
                format!("{held} bytes decompressed; at most {limit} is allowed"),
            ));
        }
        let mut head = Vec::new();
        member
            .take((MAX_HEADER_BYTES + 12) as u64)
            .read_to_end(&mut head)
            .map_err(|e| (what.clone(), e.to_string()))?;
        let header = parse_header(&head).map_err(|e| (what.clone(), e))?;
        let claimed = header
            .data_bytes()
            .and_then(|b| b.checked_add(header.data_offset as u64));
        if claimed.is_none_or(|c| c > held) {
            return Err((
                what,
                format!(
                    "its header claims shape {:?} of {} ({} bytes), but the member holds {held} \
                     bytes",
                    header.shape,
                    header.descr,
                    header
                        .data_bytes()
                        .map_or("too many".to_string(), |b| b.to_string())
                ),
            ));
        }
    }
    Ok(zip.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{Cursor, Write};

    /// An archive of one member `name.npy` with `header` (a numpy dict) and `data`.
    fn archive(name: &str, header: &str, data: &[u8]) -> Vec<u8> {
        let mut npy = b"\x93NUMPY\x01\x00".to_vec();
        let dict = format!("{header}\n");
        npy.extend((dict.len() as u16).to_le_bytes());
        npy.extend(dict.as_bytes());
        npy.extend(data);
        let mut zip = zip::ZipWriter::new(Cursor::new(Vec::new()));
        zip.start_file(
            format!("{name}.npy"),
            zip::write::SimpleFileOptions::default(),
        )
        .unwrap();
        zip.write_all(&npy).unwrap();
        zip.finish().unwrap().into_inner()
    }

    #[test]
    fn a_header_claiming_more_than_the_member_holds_is_refused_by_name() {
        let huge = archive(
            "states",
            "{'descr': '<f8', 'fortran_order': False, 'shape': (1000000, 1000000), }",
            &[0; 64],
        );
        let (what, message) = check_members(Cursor::new(huge), 1 << 30).unwrap_err();
        assert_eq!(what, "npz array `states`");
        assert!(
            message.contains("shape [1000000, 1000000] of <f8 (8000000000000 bytes)"),
            "{message}"
        );
        let overflow = archive(
            "frames",
            "{'descr': '|u1', 'fortran_order': False, 'shape': (1000000000000, 1000000000000), }",
            &[],
        );
        let (_, message) = check_members(Cursor::new(overflow), 1 << 30).unwrap_err();
        assert!(message.contains("too many bytes"), "{message}");
    }

    #[test]
    fn every_dataset_reader_checks_its_archive_first() {
        let dir = std::env::temp_dir().join(format!("tarmac-npz-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("episode_0000.npz");
        let huge = archive(
            "states",
            "{'descr': '<f8', 'fortran_order': False, 'shape': (1000000, 1000000), }",
            &[0; 64],
        );
        std::fs::write(&path, huge).unwrap();
        let ego = crate::data::Episode::read_npz(&path)
            .unwrap_err()
            .to_string();
        let world = crate::world::data::WorldEpisode::read_npz(&path)
            .unwrap_err()
            .to_string();
        let samples = crate::policy::samples::PolicySamples::read_npz(&path)
            .unwrap_err()
            .to_string();
        for err in [ego, world, samples] {
            assert!(
                err.contains("episode_0000.npz") && err.contains("npz array `states`"),
                "{err}"
            );
        }
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn honest_members_pass_and_oversized_ones_are_refused() {
        let ok = archive(
            "actions",
            "{'descr': '<f8', 'fortran_order': False, 'shape': (2, 2), }",
            &[0; 32],
        );
        assert!(check_members(Cursor::new(ok.clone()), 1 << 30).is_ok());
        let (_, message) = check_members(Cursor::new(ok), 16).unwrap_err();
        assert!(message.contains("at most 16 is allowed"), "{message}");
        let (what, _) = check_members(Cursor::new(b"not a zip".to_vec()), 1 << 30).unwrap_err();
        assert_eq!(what, "npz archive");
    }
}
