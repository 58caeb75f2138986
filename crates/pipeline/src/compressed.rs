//! Compressed camera images (`sensor_msgs/CompressedImage`, the ROS `image_transport`
//! "compressed" transport): JPEG or PNG decoded into the raw `sensor_msgs/Image` the rest of the
//! pipeline reads.
//!
//! The format string is `ORIG_PIXFMT; CODEC compressed [COMPRESSED_PIXFMT]` (compressed_image_
//! transport); the codec is taken from the data itself (JPEG and PNG signatures), so an empty or
//! foreign format string still decodes. Grey images come out `mono8` (`mono16` for a 16-bit
//! PNG), colour ones `rgb8` (JPEG and PNG store RGB whatever pixel order the encoder was fed).

use image::{DynamicImage, ImageFormat, ImageReader, Limits};
use slipmap_msgs::sensor_msgs::{CompressedImage, Image};

use crate::input::DropReason;

/// Largest side (pixels) of a compressed image that is decoded.
pub const MAX_SIDE_PX: u32 = 8192;
/// Largest decoded size (bytes).
pub const MAX_DECODED_BYTES: u64 = 256 << 20;

/// Decodes a compressed image into a raw image with the same header; a format other than JPEG
/// or PNG, a corrupt stream or a size above [`MAX_SIDE_PX`] is
/// [`DropReason::BadCompressedImage`].
pub fn decompress(m: &CompressedImage) -> Result<Image, DropReason> {
    let format = match m.data.get(..8) {
        Some([0xFF, 0xD8, 0xFF, ..]) => ImageFormat::Jpeg,
        Some([0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A]) => ImageFormat::Png,
        _ => return Err(DropReason::BadCompressedImage),
    };
    let mut reader = ImageReader::with_format(std::io::Cursor::new(&m.data[..]), format);
    let mut limits = Limits::default();
    limits.max_image_width = Some(MAX_SIDE_PX);
    limits.max_image_height = Some(MAX_SIDE_PX);
    limits.max_alloc = Some(MAX_DECODED_BYTES);
    reader.limits(limits);
    let img = reader
        .decode()
        .map_err(|_| DropReason::BadCompressedImage)?;
    let (width, height) = (img.width(), img.height());
    let (encoding, step, data) = match img {
        DynamicImage::ImageLuma8(g) => ("mono8", width, g.into_raw()),
        DynamicImage::ImageLuma16(g) => (
            "mono16",
            2 * width,
            g.into_raw().iter().flat_map(|v| v.to_le_bytes()).collect(),
        ),
        DynamicImage::ImageLumaA8(_) | DynamicImage::ImageLumaA16(_) => {
            ("mono8", width, img.into_luma8().into_raw())
        }
        other => ("rgb8", 3 * width, other.into_rgb8().into_raw()),
    };
    Ok(Image {
        header: m.header.clone(),
        height,
        width,
        encoding: encoding.into(),
        is_bigendian: 0,
        step,
        data,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{GrayImage, Luma, Rgb, RgbImage};

    fn compressed(img: &DynamicImage, format: ImageFormat, fmt: &str) -> CompressedImage {
        let mut bytes = std::io::Cursor::new(Vec::new());
        img.write_to(&mut bytes, format).unwrap();
        let mut m = CompressedImage {
            format: fmt.into(),
            data: bytes.into_inner(),
            ..Default::default()
        };
        m.header.frame_id = "left_optical".into();
        m.header.stamp.sec = 12;
        m
    }

    #[test]
    fn png_is_lossless_and_keeps_the_header() {
        let grey = GrayImage::from_fn(37, 21, |x, y| Luma([(x * 7 + y * 3) as u8]));
        let m = compressed(
            &DynamicImage::ImageLuma8(grey.clone()),
            ImageFormat::Png,
            "mono8; png compressed",
        );
        let raw = decompress(&m).unwrap();
        assert_eq!((raw.width, raw.height, raw.step), (37, 21, 37));
        assert_eq!(raw.encoding, "mono8");
        assert_eq!(raw.data, grey.into_raw());
        assert_eq!(
            (raw.header.stamp.sec, raw.header.frame_id.as_str()),
            (12, "left_optical")
        );
        let colour = RgbImage::from_fn(9, 5, |x, y| Rgb([x as u8 * 20, y as u8 * 40, 7]));
        let m = compressed(
            &DynamicImage::ImageRgb8(colour.clone()),
            ImageFormat::Png,
            "",
        );
        let raw = decompress(&m).unwrap();
        assert_eq!((raw.encoding.as_str(), raw.step), ("rgb8", 27));
        assert_eq!(raw.data, colour.into_raw());
    }

    #[test]
    fn sixteen_bit_png_stays_sixteen_bit() {
        let g = image::ImageBuffer::<Luma<u16>, Vec<u16>>::from_fn(4, 3, |x, _| {
            Luma([x as u16 * 1000])
        });
        let m = compressed(
            &DynamicImage::ImageLuma16(g),
            ImageFormat::Png,
            "mono16; png compressed",
        );
        let raw = decompress(&m).unwrap();
        assert_eq!((raw.encoding.as_str(), raw.step), ("mono16", 8));
        assert_eq!(&raw.data[2..4], &1000u16.to_le_bytes());
    }

    #[test]
    fn jpeg_decodes_close_to_the_original() {
        let grey = GrayImage::from_fn(64, 48, |x, _| Luma([(x * 4) as u8]));
        let m = compressed(
            &DynamicImage::ImageLuma8(grey.clone()),
            ImageFormat::Jpeg,
            "mono8; jpeg compressed ",
        );
        let raw = decompress(&m).unwrap();
        assert_eq!(
            (raw.encoding.as_str(), raw.width, raw.height),
            ("mono8", 64, 48)
        );
        let mean_err = raw
            .data
            .iter()
            .zip(grey.as_raw())
            .map(|(a, b)| (f64::from(*a) - f64::from(*b)).abs())
            .sum::<f64>()
            / raw.data.len() as f64;
        assert!(mean_err < 3.0, "{mean_err}");
    }

    #[test]
    fn garbage_truncated_and_huge_images_are_refused() {
        let empty = CompressedImage::default();
        assert_eq!(decompress(&empty), Err(DropReason::BadCompressedImage));
        let grey = GrayImage::from_fn(32, 32, |x, y| Luma([(x ^ y) as u8]));
        let mut m = compressed(&DynamicImage::ImageLuma8(grey), ImageFormat::Png, "");
        m.data.truncate(m.data.len() / 2);
        assert_eq!(decompress(&m), Err(DropReason::BadCompressedImage));
        // A PNG header claiming 100000 x 100000 pixels.
        let mut huge = compressed(
            &DynamicImage::ImageLuma8(GrayImage::new(1, 1)),
            ImageFormat::Png,
            "",
        );
        huge.data[16..20].copy_from_slice(&100_000u32.to_be_bytes());
        huge.data[20..24].copy_from_slice(&100_000u32.to_be_bytes());
        assert_eq!(decompress(&huge), Err(DropReason::BadCompressedImage));
    }
}
