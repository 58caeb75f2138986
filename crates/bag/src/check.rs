//! Length claims inside MCAP records, checked before the mcap crate parses them: its parser
//! reserves the whole claimed length of a string or byte array before reading it (binrw
//! `reserve_exact`), so one corrupted u32 or u64 inside a record of a few bytes asks for up to
//! 4 GiB (or 2^64 bytes), which aborts the process where memory is short. Found by the `bag`
//! fuzz target (fuzz/). Each record kind with variable-length fields is walked field by field
//! (layout: the MCAP specification, <https://mcap.dev/spec>); a claim past the record's end is
//! reported. Other malformations are left to the parser, which reports them as errors.

use mcap::records::op;

/// A field that claims more bytes than its record holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Overlong {
    /// What claims the size.
    pub what: &'static str,
    /// Bytes claimed.
    pub claimed: u64,
    /// Bytes left in the record.
    pub available: u64,
}

struct Fields<'a> {
    rest: &'a [u8],
}

/// `Err(Some(_))`: an overlong claim; `Err(None)`: the record ends early (the parser's case).
type Walk = Result<(), Option<Overlong>>;

impl Fields<'_> {
    fn skip(&mut self, n: usize) -> Walk {
        if n > self.rest.len() {
            return Err(None);
        }
        self.rest = &self.rest[n..];
        Ok(())
    }

    fn len_prefix(&mut self, bytes: usize) -> Result<u64, Option<Overlong>> {
        if bytes > self.rest.len() {
            return Err(None);
        }
        let mut v = [0u8; 8];
        v[..bytes].copy_from_slice(&self.rest[..bytes]);
        self.rest = &self.rest[bytes..];
        Ok(u64::from_le_bytes(v))
    }

    /// A u32- or u64-length-prefixed field (string, byte array, map or array by byte length).
    fn prefixed(
        &mut self,
        prefix_bytes: usize,
        what: &'static str,
    ) -> Result<&[u8], Option<Overlong>> {
        let claimed = self.len_prefix(prefix_bytes)?;
        let available = self.rest.len() as u64;
        if claimed > available {
            return Err(Some(Overlong {
                what,
                claimed,
                available,
            }));
        }
        let (field, rest) = self.rest.split_at(claimed as usize);
        self.rest = rest;
        Ok(field)
    }

    fn string(&mut self, what: &'static str) -> Walk {
        self.prefixed(4, what).map(|_| ())
    }

    /// A map of string to string: its byte length, then every key and value.
    fn string_map(&mut self, what: &'static str) -> Walk {
        let mut entries = Fields {
            rest: self.prefixed(4, what)?,
        };
        while !entries.rest.is_empty() {
            entries.string(what)?;
            entries.string(what)?;
        }
        Ok(())
    }
}

fn walk(opcode: u8, f: &mut Fields<'_>) -> Walk {
    match opcode {
        op::HEADER => {
            f.string("the header's profile")?;
            f.string("the header's library")
        }
        op::SCHEMA => {
            f.skip(2)?;
            f.string("a schema's name")?;
            f.string("a schema's encoding")?;
            f.prefixed(4, "a schema's data").map(|_| ())
        }
        op::CHANNEL => {
            f.skip(4)?;
            f.string("a channel's topic")?;
            f.string("a channel's message encoding")?;
            f.string_map("a channel's metadata")
        }
        op::CHUNK => {
            f.skip(28)?;
            f.string("a chunk's compression")?;
            f.prefixed(8, "a chunk's records").map(|_| ())
        }
        op::MESSAGE_INDEX => {
            f.skip(2)?;
            f.prefixed(4, "a message index's entries").map(|_| ())
        }
        op::CHUNK_INDEX => {
            f.skip(32)?;
            f.prefixed(4, "a chunk index's message index offsets")?;
            f.skip(8)?;
            f.string("a chunk index's compression")
        }
        op::ATTACHMENT => {
            f.skip(16)?;
            f.string("an attachment's name")?;
            f.string("an attachment's media type")?;
            f.prefixed(8, "an attachment's data").map(|_| ())
        }
        op::ATTACHMENT_INDEX => {
            f.skip(40)?;
            f.string("an attachment index's name")?;
            f.string("an attachment index's media type")
        }
        op::STATISTICS => {
            f.skip(42)?;
            f.prefixed(4, "the statistics' channel message counts")
                .map(|_| ())
        }
        op::METADATA => {
            f.string("a metadata record's name")?;
            f.string_map("a metadata record's entries")
        }
        op::METADATA_INDEX => {
            f.skip(16)?;
            f.string("a metadata index's name")
        }
        _ => Ok(()),
    }
}

/// The first field of the record `opcode` with body `body` that claims more bytes than the
/// record holds, if any.
pub(crate) fn overlong_field(opcode: u8, body: &[u8]) -> Option<Overlong> {
    walk(opcode, &mut Fields { rest: body }).err().flatten()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn string(s: &str) -> Vec<u8> {
        let mut v = (s.len() as u32).to_le_bytes().to_vec();
        v.extend(s.as_bytes());
        v
    }

    fn channel(topic_len: Option<u32>, meta_key_len: Option<u32>) -> Vec<u8> {
        let mut v = vec![1, 0, 1, 0];
        let mut t = string("/imu");
        if let Some(l) = topic_len {
            t[..4].copy_from_slice(&l.to_le_bytes());
        }
        v.extend(t);
        v.extend(string("cdr"));
        let mut entry = string("k");
        if let Some(l) = meta_key_len {
            entry[..4].copy_from_slice(&l.to_le_bytes());
        }
        entry.extend(string("v"));
        v.extend((entry.len() as u32).to_le_bytes());
        v.extend(entry);
        v
    }

    #[test]
    fn a_good_channel_passes_and_every_overlong_claim_is_named() {
        assert_eq!(overlong_field(op::CHANNEL, &channel(None, None)), None);
        let e = overlong_field(op::CHANNEL, &channel(Some(u32::MAX), None)).unwrap();
        assert_eq!(
            (e.what, e.claimed),
            ("a channel's topic", u64::from(u32::MAX))
        );
        assert!(e.available < 40, "{e:?}");
        // a key inside the metadata map, within a map whose own length is right
        let e = overlong_field(op::CHANNEL, &channel(None, Some(1 << 31))).unwrap();
        assert_eq!(e.what, "a channel's metadata");
        assert_eq!(e.claimed, 1 << 31);
    }

    #[test]
    fn a_chunk_claiming_2_to_the_64_bytes_of_records_is_overlong() {
        let mut body = vec![0u8; 28];
        body.extend(string("zstd"));
        body.extend(u64::MAX.to_le_bytes());
        body.extend([1, 2, 3]);
        let e = overlong_field(op::CHUNK, &body).unwrap();
        assert_eq!(
            (e.what, e.claimed, e.available),
            ("a chunk's records", u64::MAX, 3)
        );
        // the same chunk with its true length
        let n = body.len();
        body[n - 11..n - 3].copy_from_slice(&3u64.to_le_bytes());
        assert_eq!(overlong_field(op::CHUNK, &body), None);
    }

    #[test]
    fn short_records_and_unknown_opcodes_are_left_to_the_parser() {
        assert_eq!(overlong_field(op::SCHEMA, &[1]), None);
        assert_eq!(overlong_field(op::MESSAGE, &[0xff; 30]), None);
        assert_eq!(overlong_field(0x80, &[0xff; 30]), None);
    }
}
