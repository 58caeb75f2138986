//! Compressed camera topics (`<image topic>/compressed`, sensor_msgs/CompressedImage) replay
//! like raw ones: a tiny-world bag whose stereo images are re-encoded as PNG gives the same
//! samples, models and costmap error as the raw bag (PNG is lossless); as JPEG it still learns
//! and predicts.

#![allow(clippy::unwrap_used)] // test helpers

mod common;

use std::path::Path;

use common::{replay_defaults, shared_data, simulate};
use image::{DynamicImage, ImageFormat, RgbImage};
use slipmap_bag::{BagReader, BagWriter, QosProfile, WriterOptions};
use slipmap_msgs::sensor_msgs::{CompressedImage, Image};
use slipmap_msgs::RosMessage;
use slipmap_pipeline::input::compressed_topic;

/// Copies `src` to `dst` with every rgb8 `sensor_msgs/Image` re-encoded as `format` on
/// `<topic>/compressed` (the raw image topics are left out).
fn transcode(src: &Path, dst: &Path, format: ImageFormat) -> usize {
    let reader = BagReader::open(src).unwrap();
    let mut w = BagWriter::create(dst, WriterOptions::default()).unwrap();
    let mut added = std::collections::BTreeSet::new();
    let mut n_images = 0;
    for m in reader.messages(None).unwrap() {
        let m = m.unwrap();
        let (topic, type_name, schema, data) = if &*m.type_name == Image::TYPE_NAME {
            let img: Image = m.decode().unwrap();
            assert_eq!(img.encoding, "rgb8");
            assert_eq!(img.step, 3 * img.width);
            let rgb = RgbImage::from_raw(img.width, img.height, img.data).unwrap();
            let mut bytes = std::io::Cursor::new(Vec::new());
            DynamicImage::ImageRgb8(rgb)
                .write_to(&mut bytes, format)
                .unwrap();
            let c = CompressedImage {
                header: img.header,
                format: format!("rgb8; {} compressed rgb8", format.extensions_str()[0]),
                data: bytes.into_inner(),
            };
            n_images += 1;
            (
                compressed_topic(&m.topic),
                CompressedImage::TYPE_NAME.to_string(),
                CompressedImage::SCHEMA_TEXT,
                slipmap_msgs::encode_cdr(&c).unwrap(),
            )
        } else {
            let schema = slipmap_msgs::schema_text_for(&m.type_name).unwrap_or("");
            (m.topic.to_string(), m.type_name.to_string(), schema, m.data)
        };
        if added.insert(topic.clone()) {
            w.add_topic_raw(&topic, &type_name, schema, QosProfile::default())
                .unwrap();
        }
        w.write_raw(&topic, m.log_time_ns, &data).unwrap();
    }
    w.finish().unwrap();
    n_images
}

#[test]
fn compressed_images_replay_like_raw_ones() {
    if shared_data().is_none() {
        eprintln!("skipping: ../shared/data not found (the tiny world's textures)");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let raw = tmp.path().join("raw");
    simulate("config/worlds/tiny.yaml", "40", &[], &raw);
    let (png, jpeg) = (tmp.path().join("png.mcap"), tmp.path().join("jpeg.mcap"));
    let n = transcode(&raw, &png, ImageFormat::Png);
    assert!(n > 100, "{n} images");
    assert_eq!(transcode(&raw, &jpeg, ImageFormat::Jpeg), n);
    let r_raw = replay_defaults(&raw, &tmp.path().join("out_raw"));
    let r_png = replay_defaults(&png, &tmp.path().join("out_png"));
    let r_jpeg = replay_defaults(&jpeg, &tmp.path().join("out_jpeg"));
    // Lossless: the same run.
    for k in ["samples", "models", "costmaps", "frames"] {
        assert_eq!(r_png[k], r_raw[k], "{k}");
    }
    assert!(r_raw["samples"].as_u64().unwrap() >= 20);
    assert_eq!(r_png["costmap"]["ahead"], r_raw["costmap"]["ahead"]);
    // JPEG: decoded, learnt from and predicted on; no image refused.
    assert!(r_jpeg["samples"].as_u64().unwrap() * 10 >= r_raw["samples"].as_u64().unwrap() * 8);
    assert!(r_jpeg["models"].as_u64().unwrap() >= 1);
    assert!(r_jpeg["costmap"]["ahead"]["cells"].as_u64().unwrap() > 0);
    for r in [&r_png, &r_jpeg] {
        let drops = r["drops"].to_string();
        assert!(!drops.contains("bad_compressed_image"), "{drops}");
    }
}
