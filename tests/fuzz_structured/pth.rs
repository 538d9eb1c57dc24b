//! Official `.pth` checkpoints with hostile integers: the pickle walked opcode by opcode to
//! find the integers of its tensor records, re-encoded with hostile values, re-zipped.

use super::*;

/// Where the integers are in a torch pickle (protocol 2, as `torch.save` writes it): the byte
/// range of each BININT1/BININT2/BININT/LONG1 operation, found by walking the opcodes. Sizes,
/// strides, storage offsets and element counts are all among them.
pub(crate) fn pickle_ints(pkl: &[u8]) -> Vec<(usize, usize)> {
    let mut ints = Vec::new();
    let mut i = 0;
    let u32_at = |i: usize| u32::from_le_bytes(pkl[i..i + 4].try_into().expect("4 bytes")) as usize;
    while i < pkl.len() {
        let op = pkl[i];
        let arg = match op {
            b'K' => 1,
            b'M' => 2,
            b'J' => 4,
            0x8a => 1 + pkl[i + 1] as usize,
            0x80 | b'q' | b'h' => 1,
            b'r' | b'j' => 4,
            b'G' => 8,
            b'X' | b'T' => 4 + u32_at(i + 1),
            b'U' | 0x8c => 1 + pkl[i + 1] as usize,
            b'c' => {
                let nl1 = pkl[i + 1..]
                    .iter()
                    .position(|&b| b == b'\n')
                    .expect("module line")
                    + 1;
                let nl2 = pkl[i + 1 + nl1..]
                    .iter()
                    .position(|&b| b == b'\n')
                    .expect("name line")
                    + 1;
                nl1 + nl2
            }
            b'(' | b'}' | b')' | b']' | 0x85 | 0x86 | 0x87 | b't' | 0x88 | 0x89 | b'R' | b'Q'
            | b'u' | b's' | b'e' | b'a' | b'N' | b'b' | b'0' => 0,
            b'.' => break,
            other => panic!("opcode {other:#x} at {i}: extend the walker"),
        };
        if matches!(op, b'K' | b'M' | b'J' | 0x8a) {
            ints.push((i, i + 1 + arg));
        }
        i += 1 + arg;
    }
    ints
}

/// An integer as the shortest pickle operation that holds it.
pub(crate) fn pickle_int(v: i64) -> Vec<u8> {
    if (0..256).contains(&v) {
        vec![b'K', v as u8]
    } else if (i32::MIN as i64..=i32::MAX as i64).contains(&v) {
        let mut b = vec![b'J'];
        b.extend_from_slice(&(v as i32).to_le_bytes());
        b
    } else {
        let mut b = vec![0x8a, 8];
        b.extend_from_slice(&v.to_le_bytes());
        b
    }
}

/// The official checkpoint fixture's zip entries, with `data.pkl` named.
pub(crate) fn official_entries() -> (Vec<(String, Vec<u8>)>, usize) {
    use std::io::Read;
    let src = std::fs::File::open(common::fixture("official/model_000096.pth")).expect("fixture");
    let mut zin = zip::ZipArchive::new(src).expect("zip");
    let mut entries = Vec::new();
    let mut pkl = usize::MAX;
    for i in 0..zin.len() {
        let mut e = zin.by_index(i).expect("entry");
        let name = e.name().expect("entry name").to_string();
        let mut bytes = Vec::new();
        e.read_to_end(&mut bytes).expect("read");
        if name.ends_with("data.pkl") {
            pkl = i;
        }
        entries.push((name, bytes));
    }
    assert!(pkl != usize::MAX, "the fixture has a data.pkl");
    (entries, pkl)
}

pub(crate) fn zip_of(entries: &[(String, Vec<u8>)]) -> Vec<u8> {
    use std::io::Write;
    let mut zout = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    for (name, bytes) in entries {
        let opts = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Stored);
        zout.start_file(name.as_str(), opts).expect("start");
        zout.write_all(bytes).expect("write");
    }
    zout.finish().expect("finish").into_inner()
}

/// Replacements for 1–4 of a pickle's integers: (which integer, its new value). The values are
/// what breaks tensor records: zero and negative sizes and strides, storage offsets past the
/// storage, element counts that overflow `usize` when multiplied, and near-misses (±1).
pub(crate) fn pickle_edits(n_ints: usize) -> impl Strategy<Value = Vec<(usize, i64)>> {
    let value = prop_oneof![
        Just(0i64),
        Just(-1),
        Just(1),
        (-3i64..3).prop_map(|d| 39 + d),
        Just(i32::MAX as i64),
        Just(i32::MIN as i64),
        Just(1 << 31),
        Just(1 << 40),
        Just(i64::MAX),
        Just(i64::MIN),
        0i64..100_000,
    ];
    proptest::collection::vec((0..n_ints, value), 1..5)
}
