#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test
//! Regressions of the libFuzzer targets (docs/reliability.md): every input
//! a target once crashed on (`fuzz/regressions/TARGET/`) is read again here
//! on every `cargo test`, and gives frames or an error, never a panic.

use abs_hil::log::blf::BlfReader;
use abs_hil::log::mf4::{Mf4Reader, Mf4Writer};
use abs_hil::log::{LogError, LogFrame, LogWriter};
use std::io::Cursor;
use std::path::Path;
use std::time::Duration;

fn regressions(target: &str) -> Vec<Vec<u8>> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/regressions").join(target);
    let mut files: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).collect();
    files.sort();
    assert!(!files.is_empty(), "no inputs in {}", dir.display());
    files.iter().map(|f| std::fs::read(f).unwrap()).collect()
}

fn count(it: impl Iterator<Item = Result<LogFrame, LogError>>, len: usize) -> usize {
    let n = it.take(len + 2).count();
    assert!(n <= len + 1, "a reader of {len} bytes did not end");
    n
}

#[test]
fn binary_log_inputs_that_crashed_a_reader_are_read_to_an_end() {
    for bytes in regressions("binary_logs") {
        if let Ok(r) = BlfReader::new(Cursor::new(&bytes)) {
            count(r, bytes.len());
        }
        if let Ok(r) = Mf4Reader::new(Cursor::new(&bytes)) {
            count(r, bytes.len());
        }
    }
}

/// The finding: an MF4 block whose length field is below the 24-byte
/// block header underflowed `len - 24` (a panic with overflow checks, a
/// read to the end of the file without). It is now an error naming it.
#[test]
fn an_mf4_block_shorter_than_its_header_is_an_error_naming_it() {
    let mut w = Mf4Writer::new(Cursor::new(Vec::new())).unwrap();
    w.write(&LogFrame::data_frame(Duration::ZERO, 0x100, false, &[1, 2, 3]).unwrap()).unwrap();
    w.finish().unwrap();
    let good = w.into_inner().unwrap().into_inner();
    // The header block (##HD) follows the 64-byte ID block; its length is
    // the u64 at offset 8 of the block.
    assert_eq!(&good[64..68], b"##HD");
    for len in 0u64..24 {
        let mut bytes = good.clone();
        bytes[72..80].copy_from_slice(&len.to_le_bytes());
        let e = Mf4Reader::new(Cursor::new(&bytes)).err().unwrap().to_string();
        assert!(e.contains(&format!("block of {len} bytes is shorter than its 24-byte header")), "{e}");
    }
}
