//! The checksummed envelope every file of the data directory is written in.
//!
//! A sealed file is one JSON object, `{"checksum":"crc32:<8 hex>","<field>":<body>}` and a
//! newline, where the CRC-32 is over the body's exact bytes. The layout is fixed, so the
//! body is found by position, not by parsing and re-encoding: a re-encoded body need not
//! be the bytes that were summed (a float may print differently), and a checksum that
//! sometimes fails on a sound file would teach operators to ignore it. A CRC finds a
//! flipped digit or a torn write; it does not stop someone who can write the directory
//! from forging a file, which nothing short of a key could.

const PREFIX: &[u8] = b"{\"checksum\":\"crc32:";
const SUFFIX: &[u8] = b"}\n";
const HEX_DIGITS: usize = 8;

/// Why a file that starts as a sealed file is not one.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SealError {
    /// The envelope around the body is not as written.
    #[error("the checksum envelope is damaged ({0})")]
    Layout(&'static str),
    /// The body is not the one the checksum was computed over.
    #[error("checksum mismatch: the file says {stored:08x}, its content sums to {computed:08x}")]
    Mismatch {
        /// The checksum in the file.
        stored: u32,
        /// The checksum of the body as read.
        computed: u32,
    },
}

/// `body` sealed under `field`.
pub fn seal(field: &str, body: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(body.len() + field.len() + 40);
    out.extend_from_slice(PREFIX);
    out.extend_from_slice(format!("{:08x}", crc32fast::hash(body)).as_bytes());
    out.extend_from_slice(format!("\",\"{field}\":").as_bytes());
    out.extend_from_slice(body);
    out.extend_from_slice(SUFFIX);
    out
}

/// The body of a file sealed under `field`, checked; `Ok(None)` when the file does not
/// start as a sealed file at all (written before files were sealed).
pub fn unseal<'a>(field: &str, bytes: &'a [u8]) -> Result<Option<&'a [u8]>, SealError> {
    let Some(rest) = bytes.strip_prefix(PREFIX) else {
        return Ok(None);
    };
    let (hex, rest) = rest
        .split_at_checked(HEX_DIGITS)
        .ok_or(SealError::Layout("truncated checksum"))?;
    let stored = std::str::from_utf8(hex)
        .ok()
        .filter(|h| h.bytes().all(|b| b.is_ascii_hexdigit()))
        .and_then(|h| u32::from_str_radix(h, 16).ok())
        .ok_or(SealError::Layout("the checksum is not 8 hex digits"))?;
    let rest = rest
        .strip_prefix(format!("\",\"{field}\":").as_bytes())
        .ok_or(SealError::Layout("unexpected field after the checksum"))?;
    let body = rest
        .strip_suffix(SUFFIX)
        .ok_or(SealError::Layout("truncated after the body"))?;
    let computed = crc32fast::hash(body);
    if computed == stored {
        Ok(Some(body))
    } else {
        Err(SealError::Mismatch { stored, computed })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sealed_body_comes_back_and_the_file_is_json() {
        let body = br#"{"map":"a","version":3}"#;
        let sealed = seal("map", body);
        assert_eq!(unseal("map", &sealed), Ok(Some(&body[..])));
        let json: serde_json::Value = serde_json::from_slice(&sealed).unwrap();
        assert_eq!(json["map"]["version"], 3);
    }

    /// The hostile tester's case: one digit changed and the file still parsed.
    #[test]
    fn every_flipped_digit_of_the_body_is_found() {
        let body = br#"{"map":"a","version":3,"x":[1.25,-7.5]}"#;
        let sealed = seal("map", body);
        let start = sealed.len() - SUFFIX.len() - body.len();
        for k in start..sealed.len() - SUFFIX.len() {
            if !sealed[k].is_ascii_digit() {
                continue;
            }
            let mut bad = sealed.clone();
            bad[k] = if bad[k] == b'9' { b'0' } else { bad[k] + 1 };
            assert!(
                matches!(unseal("map", &bad), Err(SealError::Mismatch { .. })),
                "byte {k} changed unnoticed"
            );
        }
    }

    #[test]
    fn a_damaged_envelope_is_an_error_and_an_unsealed_file_is_none() {
        let sealed = seal("map", b"{}");
        assert!(unseal("map", &sealed[..sealed.len() - 1]).is_err());
        assert!(unseal("map", &sealed[..PREFIX.len() + 3]).is_err());
        assert!(unseal("record", &sealed).is_err());
        assert_eq!(unseal("map", br#"{"map":"a","version":1}"#), Ok(None));
    }
}
