//! A check that every length-prefixed field of an MCAP record lies within the record, made
//! before the `mcap` crate parses it: that crate reserves a string's or map's stated length
//! before reading it, so a damaged length (up to 4 GiB) would abort the process on a small
//! robot computer rather than give an error.

use mcap::records::op;

/// A field of a record's layout.
#[derive(Clone, Copy)]
enum Field {
    /// Fixed-size bytes.
    Fixed(usize),
    /// A u32 length and that many bytes (a string, or bytes).
    Str,
    /// A u32 length and that many bytes of string pairs (`Map<string, string>`).
    StrMap,
    /// A u32 length and that many bytes of fixed-size entries.
    Array32,
    /// A u64 length and that many bytes.
    Bytes64,
}

use Field::{Array32, Bytes64, Fixed, Str, StrMap};

/// The layout of the records whose fields have lengths (MCAP specification); `None` for the
/// fixed-size ones.
fn layout(opcode: u8) -> Option<&'static [Field]> {
    Some(match opcode {
        op::HEADER => &[Str, Str],
        op::SCHEMA => &[Fixed(2), Str, Str, Array32],
        op::CHANNEL => &[Fixed(4), Str, Str, StrMap],
        op::CHUNK => &[Fixed(28), Str, Bytes64],
        op::MESSAGE_INDEX => &[Fixed(2), Array32],
        op::CHUNK_INDEX => &[Fixed(32), Array32, Fixed(8), Str, Fixed(16)],
        op::ATTACHMENT => &[Fixed(16), Str, Str, Bytes64, Fixed(4)],
        op::ATTACHMENT_INDEX => &[Fixed(40), Str, Str],
        op::STATISTICS => &[Fixed(42), Array32],
        op::METADATA => &[Str, StrMap],
        op::METADATA_INDEX => &[Fixed(16), Str],
        _ => return None,
    })
}

/// Reads a little-endian length of `n` bytes at `at`, if there.
fn len_at(body: &[u8], at: usize, n: usize) -> Option<usize> {
    let b = body.get(at..at.checked_add(n)?)?;
    let mut v = [0u8; 8];
    v[..n].copy_from_slice(b);
    usize::try_from(u64::from_le_bytes(v)).ok()
}

/// Whether every string pair of a map's bytes lies within them.
fn map_fits(map: &[u8]) -> bool {
    let mut at = 0;
    while at < map.len() {
        for _ in 0..2 {
            let Some(n) = len_at(map, at, 4) else {
                return false;
            };
            match (at + 4).checked_add(n) {
                Some(end) if end <= map.len() => at = end,
                _ => return false,
            }
        }
    }
    true
}

/// Whether each length-prefixed field of a record with `opcode` lies within `body` (records
/// without such fields, and unknown ones, pass).
pub fn lengths_fit(opcode: u8, body: &[u8]) -> bool {
    let Some(fields) = layout(opcode) else {
        return true;
    };
    let mut at = 0usize;
    for &f in fields {
        let (prefix, is_map) = match f {
            Fixed(n) => {
                at = match at.checked_add(n) {
                    Some(end) if end <= body.len() => end,
                    _ => return false,
                };
                continue;
            }
            Str | Array32 => (4, false),
            StrMap => (4, true),
            Bytes64 => (8, false),
        };
        let Some(n) = len_at(body, at, prefix) else {
            return false;
        };
        let start = at + prefix;
        let end = match start.checked_add(n) {
            Some(end) if end <= body.len() => end,
            _ => return false,
        };
        if is_map && !map_fits(&body[start..end]) {
            return false;
        }
        at = end;
    }
    true
}

#[cfg(test)]
mod tests {
    use super::lengths_fit;
    use mcap::records::op;

    fn string(s: &str) -> Vec<u8> {
        let mut v = (s.len() as u32).to_le_bytes().to_vec();
        v.extend_from_slice(s.as_bytes());
        v
    }

    #[test]
    fn a_channel_whose_lengths_fit_passes_and_a_4_gib_topic_does_not() {
        let mut ch = vec![1, 0, 2, 0];
        ch.extend(string("/odom"));
        ch.extend(string("cdr"));
        let mut map = string("k");
        map.extend(string("v"));
        ch.extend((map.len() as u32).to_le_bytes());
        ch.extend(&map);
        assert!(lengths_fit(op::CHANNEL, &ch));
        // the same record through mcap itself
        assert!(mcap::parse_record(op::CHANNEL, &ch).is_ok());
        let mut bomb = ch.clone();
        bomb[4..8].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(!lengths_fit(op::CHANNEL, &bomb));
        // a map entry that runs past the map
        let mut bad_map = ch.clone();
        let k = ch.len() - map.len();
        bad_map[k..k + 4].copy_from_slice(&100u32.to_le_bytes());
        assert!(!lengths_fit(op::CHANNEL, &bad_map));
        // cut short
        assert!(!lengths_fit(op::CHANNEL, &ch[..ch.len() - 1]));
        assert!(!lengths_fit(op::CHANNEL, &ch[..3]));
        // fixed-size records pass whatever their bytes
        assert!(lengths_fit(op::MESSAGE, &[0; 3]));
    }
}
