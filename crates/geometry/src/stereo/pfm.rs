//! PFM (portable float map) encoding in the Middlebury convention: header `Pf` (grey) or `PF`
//! (colour), `width height`, a scale whose sign gives the byte order (negative = little endian),
//! then float32 rows stored bottom-to-top. Middlebury marks unknown disparity with `inf`.

use crate::error::{GeometryError, Result};
use crate::stereo::DisparityMap;

/// A decoded PFM image, rows top-to-bottom, channels interleaved.
#[derive(Debug, Clone, PartialEq)]
pub struct Pfm {
    /// Width (px).
    pub width: usize,
    /// Height (px).
    pub height: usize,
    /// 1 (`Pf`) or 3 (`PF`).
    pub channels: usize,
    /// Samples, top row first (as displayed), values as stored (inf kept).
    pub data: Vec<f32>,
}

fn token(bytes: &[u8], pos: &mut usize) -> Result<String> {
    while *pos < bytes.len() && bytes[*pos].is_ascii_whitespace() {
        *pos += 1;
    }
    let start = *pos;
    while *pos < bytes.len() && !bytes[*pos].is_ascii_whitespace() {
        *pos += 1;
    }
    if start == *pos {
        return Err(GeometryError::Pfm("truncated header".into()));
    }
    String::from_utf8(bytes[start..*pos].to_vec())
        .map_err(|_| GeometryError::Pfm("header is not ASCII".into()))
}

/// Decodes PFM bytes.
pub fn decode(bytes: &[u8]) -> Result<Pfm> {
    let mut pos = 0;
    let magic = token(bytes, &mut pos)?;
    let channels = match magic.as_str() {
        "Pf" => 1,
        "PF" => 3,
        m => {
            return Err(GeometryError::Pfm(format!(
                "bad magic `{m}`, expected `Pf` or `PF`"
            )))
        }
    };
    let parse_dim = |s: String| -> Result<usize> {
        s.parse::<usize>()
            .ok()
            .filter(|v| *v > 0 && *v < 1 << 16)
            .ok_or_else(|| GeometryError::Pfm(format!("bad dimension `{s}`")))
    };
    let width = parse_dim(token(bytes, &mut pos)?)?;
    let height = parse_dim(token(bytes, &mut pos)?)?;
    let scale_s = token(bytes, &mut pos)?;
    let scale: f32 = scale_s
        .parse()
        .ok()
        .filter(|s: &f32| s.is_finite() && *s != 0.0)
        .ok_or_else(|| GeometryError::Pfm(format!("bad scale `{scale_s}`")))?;
    // Exactly one whitespace byte separates the header from the data.
    pos += 1;
    let n = width * height * channels;
    let need = n * 4;
    let body = bytes.get(pos..).unwrap_or(&[]);
    if body.len() < need {
        return Err(GeometryError::Pfm(format!(
            "truncated data: {} bytes, need {need}",
            body.len()
        )));
    }
    let little = scale < 0.0;
    let row_len = width * channels;
    let mut data = vec![0f32; n];
    for (file_row, chunk) in body[..need].chunks_exact(row_len * 4).enumerate() {
        let y = height - 1 - file_row;
        for (o, b) in data[y * row_len..(y + 1) * row_len]
            .iter_mut()
            .zip(chunk.chunks_exact(4))
        {
            let arr = [b[0], b[1], b[2], b[3]];
            *o = if little {
                f32::from_le_bytes(arr)
            } else {
                f32::from_be_bytes(arr)
            };
        }
    }
    Ok(Pfm {
        width,
        height,
        channels,
        data,
    })
}

/// Encodes a grey float map (rows top-to-bottom) as little-endian PFM (scale -1).
pub fn encode(width: usize, height: usize, data_top_to_bottom: &[f32]) -> Result<Vec<u8>> {
    if data_top_to_bottom.len() != width * height {
        return Err(GeometryError::Pfm(format!(
            "{} samples for {width}x{height}",
            data_top_to_bottom.len()
        )));
    }
    let mut out = format!("Pf\n{width} {height}\n-1\n").into_bytes();
    out.reserve(width * height * 4);
    for y in (0..height).rev() {
        for v in &data_top_to_bottom[y * width..(y + 1) * width] {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    Ok(out)
}

/// Decodes a grey PFM disparity map; `inf`, `NaN` and negative values become invalid.
pub fn decode_disparity(bytes: &[u8]) -> Result<DisparityMap> {
    let p = decode(bytes)?;
    if p.channels != 1 {
        return Err(GeometryError::Pfm(
            "disparity PFM must have one channel (`Pf`)".into(),
        ));
    }
    DisparityMap::from_vec(p.width, p.height, p.data)
}

/// Encodes a disparity map as PFM with `inf` for invalid pixels (Middlebury convention).
pub fn encode_disparity(map: &DisparityMap) -> Result<Vec<u8>> {
    let data: Vec<f32> = map
        .as_slice()
        .iter()
        .map(|d| if d.is_finite() { *d } else { f32::INFINITY })
        .collect();
    encode(map.width(), map.height(), &data)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_row_order() {
        let data = vec![1.0, 2.0, 3.0, 4.0, 5.0, f32::INFINITY];
        let bytes = encode(3, 2, &data).unwrap();
        // The first stored row is the bottom row.
        let hdr = b"Pf\n3 2\n-1\n".len();
        assert_eq!(
            f32::from_le_bytes(bytes[hdr..hdr + 4].try_into().unwrap()),
            4.0
        );
        let p = decode(&bytes).unwrap();
        assert_eq!((p.width, p.height, p.channels), (3, 2, 1));
        assert_eq!(p.data[..5], data[..5]);
        assert!(p.data[5].is_infinite());
        let m = decode_disparity(&bytes).unwrap();
        assert_eq!(m.get(2, 1), None);
        assert_eq!(m.get(0, 1), Some(4.0));
        let back = decode_disparity(&encode_disparity(&m).unwrap()).unwrap();
        let bits = |m: &DisparityMap| m.as_slice().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&back), bits(&m));
    }

    #[test]
    fn big_endian_and_errors() {
        let mut b = b"Pf\n1 1\n1.0\n".to_vec();
        b.extend_from_slice(&2.5f32.to_be_bytes());
        assert_eq!(decode(&b).unwrap().data, vec![2.5]);
        assert!(decode(b"P5\n1 1\n-1\n\0\0\0\0").is_err());
        assert!(decode(b"Pf\n2 2\n-1\n\0\0\0\0").is_err());
        assert!(decode(b"Pf\n0 2\n-1\n").is_err());
        assert!(decode(b"Pf\n1 1\nx\n\0\0\0\0").is_err());
        assert!(decode(b"Pf").is_err());
        assert!(decode(b"").is_err());
        assert!(encode(2, 2, &[1.0]).is_err());
    }
}
