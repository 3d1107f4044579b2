//! `sensor_msgs`.

use serde::{Deserialize, Serialize};

use super::{impl_message, Header};

/// `sensor_msgs/msg/Image`: an uncompressed image, rows top to bottom.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Image {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    /// Pixel layout, e.g. `rgb8` (see [`encodings`]).
    pub encoding: String,
    pub is_bigendian: u8,
    /// Bytes per row.
    pub step: u32,
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

/// Encodings used by the stack (names from ROS's `sensor_msgs/image_encodings.hpp`).
pub mod encodings {
    pub const RGB8: &str = "rgb8";
    pub const BGR8: &str = "bgr8";
    pub const MONO8: &str = "mono8";
    pub const MONO16: &str = "mono16";
    pub const FLOAT32: &str = "32FC1";

    /// Bytes per pixel of an encoding this crate knows, `None` otherwise.
    pub fn bytes_per_pixel(encoding: &str) -> Option<u32> {
        match encoding {
            RGB8 | BGR8 => Some(3),
            MONO8 => Some(1),
            MONO16 => Some(2),
            FLOAT32 => Some(4),
            _ => None,
        }
    }
}

impl Image {
    /// A tightly packed `rgb8` image.
    pub fn rgb8(header: Header, width: u32, height: u32, data: Vec<u8>) -> Self {
        Self {
            header,
            height,
            width,
            encoding: encodings::RGB8.to_string(),
            is_bigendian: 0,
            step: width * 3,
            data,
        }
    }
}

fn validate_image(img: &Image) -> Result<(), String> {
    let expected = img.step as u64 * img.height as u64;
    if img.data.len() as u64 != expected {
        return Err(format!(
            "data has {} bytes, step {} x height {} needs {expected}",
            img.data.len(),
            img.step,
            img.height
        ));
    }
    if let Some(bpp) = encodings::bytes_per_pixel(&img.encoding) {
        if (img.step as u64) < img.width as u64 * bpp as u64 {
            return Err(format!(
                "step {} is shorter than width {} x {bpp} bytes of `{}`",
                img.step, img.width, img.encoding
            ));
        }
    }
    Ok(())
}
impl_message!(Image, "sensor_msgs/msg/Image", validate_image);

/// `sensor_msgs/msg/JointState`: each of position, velocity, effort is empty or one value per name.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    pub header: Header,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

fn validate_joint_state(js: &JointState) -> Result<(), String> {
    let n = js.name.len();
    for (field, values) in [
        ("position", &js.position),
        ("velocity", &js.velocity),
        ("effort", &js.effort),
    ] {
        if !values.is_empty() && values.len() != n {
            return Err(format!(
                "{field} has {} values for {n} joint names",
                values.len()
            ));
        }
    }
    Ok(())
}
impl_message!(
    JointState,
    "sensor_msgs/msg/JointState",
    validate_joint_state
);
