//! A safetensors file's header alone: tensor names and element counts without reading the
//! data (the ONNX engine counts a checkpoint's parameters this way instead of loading ~1 GB).

use std::io::Read;
use std::path::Path;

use ace_core::{Error, Result};

/// Headers beyond this are not a real checkpoint's (safetensors itself caps them at 100 MB).
const MAX_HEADER: u64 = 100 << 20;

/// `(name, elements)` of every tensor in the file, in the header's order.
///
/// # Errors
/// [`ace_core::ErrorKind::ConfigInvalid`] naming the file when it cannot be read or its header
/// is not safetensors'.
pub fn read(path: &Path) -> Result<Vec<(String, usize)>> {
    let bad = |why: String| Error::config(format!("{}: {why}", path.display()));
    let mut f = std::fs::File::open(path).map_err(|e| bad(e.to_string()))?;
    let mut len = [0u8; 8];
    f.read_exact(&mut len)
        .map_err(|e| bad(format!("no safetensors header ({e})")))?;
    let len = u64::from_le_bytes(len);
    if len > MAX_HEADER {
        return Err(bad(format!(
            "a safetensors header of {len} bytes is not plausible"
        )));
    }
    let mut text = vec![0u8; len as usize];
    f.read_exact(&mut text)
        .map_err(|e| bad(format!("truncated safetensors header ({e})")))?;
    let header: serde_json::Map<String, serde_json::Value> =
        serde_json::from_slice(&text).map_err(|e| bad(format!("safetensors header: {e}")))?;
    header
        .into_iter()
        .filter(|(k, _)| k != "__metadata__")
        .map(|(k, v)| {
            let shape = v
                .get("shape")
                .and_then(|s| s.as_array())
                .ok_or_else(|| bad(format!("tensor `{k}` has no shape")))?;
            let n = shape
                .iter()
                .map(|d| d.as_u64().map(|d| d as usize))
                .product::<Option<usize>>()
                .ok_or_else(|| bad(format!("tensor `{k}` has a non-integer dimension")))?;
            Ok((k, n))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_elements_without_reading_data() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.safetensors");
        let header = br#"{"__metadata__":{"a":"b"},"x":{"dtype":"F32","shape":[2,3],"data_offsets":[0,24]},"y":{"dtype":"F32","shape":[],"data_offsets":[24,28]}}"#;
        let mut bytes = (header.len() as u64).to_le_bytes().to_vec();
        bytes.extend_from_slice(header);
        bytes.extend_from_slice(&[0u8; 28]);
        std::fs::write(&p, bytes).unwrap();
        let mut got = read(&p).unwrap();
        got.sort();
        assert_eq!(got, vec![("x".to_string(), 6), ("y".to_string(), 1)]);
        std::fs::write(&p, [0xffu8; 8]).unwrap();
        assert!(read(&p).unwrap_err().to_string().contains("not plausible"));
    }
}
