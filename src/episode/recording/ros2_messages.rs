//! The ROS 2 message types of the episode layout (sensor_msgs, geometry_msgs, std_msgs,
//! tf2_msgs), their `ros2msg` schema texts as rosbag2 stores them in MCAP (the top-level
//! definition, then each dependency after a line of 80 `=` and `MSG: pkg/Type`), and their CDR
//! encoding. Times are nanoseconds since the Unix epoch in `stamp_ns`; lengths are metres,
//! angles radians, quaternions `[x, y, z, w]`.

use super::cdr::{CdrError, CdrReader, CdrWriter};

/// `builtin_interfaces/Time` and `std_msgs/Header` definitions, shared by most schemas.
const TIME_DEF: &str = "int32 sec\nuint32 nanosec\n";
const HEADER_DEF: &str = "builtin_interfaces/Time stamp\nstring frame_id\n";
const POINT_DEF: &str = "float64 x\nfloat64 y\nfloat64 z\n";
const QUATERNION_DEF: &str = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n";

/// Joins a top-level definition with its dependencies the way rosbag2 does.
fn schema_text(top: &str, dependencies: &[(&str, &str)]) -> String {
    let mut text = top.to_string();
    for (name, definition) in dependencies {
        text.push_str(
            "================================================================================\n",
        );
        text.push_str(&format!("MSG: {name}\n{definition}"));
    }
    text
}

/// A ROS 2 message type of the layout: its schema name and definition text.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ros2Type {
    CompressedImage,
    Image,
    CameraInfo,
    JointState,
    PoseStamped,
    Float64,
    Float64MultiArray,
    String,
    TfMessage,
}

impl Ros2Type {
    /// The MCAP schema name (`pkg/msg/Type`), as rosbag2 and Foxglove expect.
    pub fn schema_name(self) -> &'static str {
        match self {
            Ros2Type::CompressedImage => "sensor_msgs/msg/CompressedImage",
            Ros2Type::Image => "sensor_msgs/msg/Image",
            Ros2Type::CameraInfo => "sensor_msgs/msg/CameraInfo",
            Ros2Type::JointState => "sensor_msgs/msg/JointState",
            Ros2Type::PoseStamped => "geometry_msgs/msg/PoseStamped",
            Ros2Type::Float64 => "std_msgs/msg/Float64",
            Ros2Type::Float64MultiArray => "std_msgs/msg/Float64MultiArray",
            Ros2Type::String => "std_msgs/msg/String",
            Ros2Type::TfMessage => "tf2_msgs/msg/TFMessage",
        }
    }

    /// The `ros2msg` schema text.
    pub fn schema_text(self) -> String {
        let header = ("std_msgs/Header", HEADER_DEF);
        let time = ("builtin_interfaces/Time", TIME_DEF);
        match self {
            Ros2Type::CompressedImage => schema_text(
                "std_msgs/Header header\nstring format\nuint8[] data\n",
                &[header, time],
            ),
            Ros2Type::Image => schema_text(
                "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n\
                 uint8 is_bigendian\nuint32 step\nuint8[] data\n",
                &[header, time],
            ),
            Ros2Type::CameraInfo => schema_text(
                "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\n\
                 float64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\n\
                 uint32 binning_y\nsensor_msgs/RegionOfInterest roi\n",
                &[
                    header,
                    time,
                    (
                        "sensor_msgs/RegionOfInterest",
                        "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\n\
                         bool do_rectify\n",
                    ),
                ],
            ),
            Ros2Type::JointState => schema_text(
                "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n\
                 float64[] effort\n",
                &[header, time],
            ),
            Ros2Type::PoseStamped => schema_text(
                "std_msgs/Header header\ngeometry_msgs/Pose pose\n",
                &[
                    header,
                    time,
                    (
                        "geometry_msgs/Pose",
                        "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
                    ),
                    ("geometry_msgs/Point", POINT_DEF),
                    ("geometry_msgs/Quaternion", QUATERNION_DEF),
                ],
            ),
            Ros2Type::Float64 => "float64 data\n".to_string(),
            Ros2Type::Float64MultiArray => schema_text(
                "std_msgs/MultiArrayLayout layout\nfloat64[] data\n",
                &[
                    (
                        "std_msgs/MultiArrayLayout",
                        "std_msgs/MultiArrayDimension[] dim\nuint32 data_offset\n",
                    ),
                    (
                        "std_msgs/MultiArrayDimension",
                        "string label\nuint32 size\nuint32 stride\n",
                    ),
                ],
            ),
            Ros2Type::String => "string data\n".to_string(),
            Ros2Type::TfMessage => schema_text(
                "geometry_msgs/TransformStamped[] transforms\n",
                &[
                    (
                        "geometry_msgs/TransformStamped",
                        "std_msgs/Header header\nstring child_frame_id\n\
                         geometry_msgs/Transform transform\n",
                    ),
                    header,
                    time,
                    (
                        "geometry_msgs/Transform",
                        "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n",
                    ),
                    ("geometry_msgs/Vector3", POINT_DEF),
                    ("geometry_msgs/Quaternion", QUATERNION_DEF),
                ],
            ),
        }
    }
}

/// `std_msgs/Header`.
#[derive(Clone, Debug, PartialEq)]
pub struct Header {
    pub stamp_ns: u64,
    pub frame_id: String,
}

impl Header {
    fn encode(&self, w: &mut CdrWriter) {
        // builtin_interfaces/Time: int32 seconds (valid until 2038) + nanoseconds.
        let sec = (self.stamp_ns / 1_000_000_000).min(i32::MAX as u64) as i32;
        w.i32(sec);
        w.u32((self.stamp_ns % 1_000_000_000) as u32);
        w.string(&self.frame_id);
    }
    fn decode(r: &mut CdrReader) -> Result<Self, CdrError> {
        let sec = r.i32("header.stamp.sec")?;
        let nanosec = r.u32("header.stamp.nanosec")?;
        let frame_id = r.string("header.frame_id")?;
        // A negative stamp (before 1970) is clamped to 0: only ordering matters here.
        let stamp_ns = (sec.max(0) as u64) * 1_000_000_000 + nanosec as u64;
        Ok(Self { stamp_ns, frame_id })
    }
}

/// `sensor_msgs/CompressedImage`; `format` is `png` or `jpeg` (ROS also writes e.g.
/// `rgb8; png compressed bgr8`, which the reader accepts by looking for those words).
#[derive(Clone, Debug, PartialEq)]
pub struct CompressedImage<'a> {
    pub header: Header,
    pub format: String,
    pub data: &'a [u8],
}

impl<'a> CompressedImage<'a> {
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        self.header.encode(&mut w);
        w.string(&self.format);
        w.bytes(self.data);
        w.finish()
    }
    pub fn decode(bytes: &'a [u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(bytes)?;
        Ok(Self {
            header: Header::decode(&mut r)?,
            format: r.string("format")?,
            data: r.bytes("data")?,
        })
    }
}

/// `sensor_msgs/Image`: raw pixels, `step` bytes per row, `encoding` e.g. `rgb8`, `bgr8`,
/// `mono8` (the reader converts those three to RGB8 and refuses others by name).
#[derive(Clone, Debug, PartialEq)]
pub struct Image<'a> {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub encoding: String,
    pub is_bigendian: u8,
    pub step: u32,
    pub data: &'a [u8],
}

impl<'a> Image<'a> {
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        self.header.encode(&mut w);
        w.u32(self.height);
        w.u32(self.width);
        w.string(&self.encoding);
        w.u8(self.is_bigendian);
        w.u32(self.step);
        w.bytes(self.data);
        w.finish()
    }
    pub fn decode(bytes: &'a [u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(bytes)?;
        Ok(Self {
            header: Header::decode(&mut r)?,
            height: r.u32("height")?,
            width: r.u32("width")?,
            encoding: r.string("encoding")?,
            is_bigendian: r.u8("is_bigendian")?,
            step: r.u32("step")?,
            data: r.bytes("data")?,
        })
    }
}

/// `sensor_msgs/CameraInfo` (the fields the layout uses; binning 0, empty ROI on write).
#[derive(Clone, Debug, PartialEq)]
pub struct CameraInfo {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub distortion_model: String,
    pub d: Vec<f64>,
    /// Row-major 3×3 intrinsics [fx 0 cx; 0 fy cy; 0 0 1].
    pub k: [f64; 9],
    pub r: [f64; 9],
    /// Row-major 3×4 projection matrix.
    pub p: [f64; 12],
}

impl CameraInfo {
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        self.header.encode(&mut w);
        w.u32(self.height);
        w.u32(self.width);
        w.string(&self.distortion_model);
        w.f64_sequence(&self.d);
        w.f64_array(&self.k);
        w.f64_array(&self.r);
        w.f64_array(&self.p);
        w.u32(0); // binning_x
        w.u32(0); // binning_y
        for _ in 0..4 {
            w.u32(0); // roi x_offset, y_offset, height, width
        }
        w.bool(false); // roi.do_rectify
        w.finish()
    }
    pub fn decode(bytes: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(bytes)?;
        Ok(Self {
            header: Header::decode(&mut r)?,
            height: r.u32("height")?,
            width: r.u32("width")?,
            distortion_model: r.string("distortion_model")?,
            d: r.f64_sequence("d")?,
            k: r.f64_array::<9>("k")?,
            r: r.f64_array::<9>("r")?,
            p: r.f64_array::<12>("p")?,
        })
    }
}

/// `sensor_msgs/JointState`.
#[derive(Clone, Debug, PartialEq)]
pub struct JointState {
    pub header: Header,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

impl JointState {
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        self.header.encode(&mut w);
        w.string_sequence(&self.name);
        w.f64_sequence(&self.position);
        w.f64_sequence(&self.velocity);
        w.f64_sequence(&self.effort);
        w.finish()
    }
    pub fn decode(bytes: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(bytes)?;
        Ok(Self {
            header: Header::decode(&mut r)?,
            name: r.string_sequence("name")?,
            position: r.f64_sequence("position")?,
            velocity: r.f64_sequence("velocity")?,
            effort: r.f64_sequence("effort")?,
        })
    }
}

/// `geometry_msgs/PoseStamped`.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseStamped {
    pub header: Header,
    pub position_m: [f64; 3],
    /// `[x, y, z, w]`.
    pub orientation_xyzw: [f64; 4],
}

impl PoseStamped {
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        self.header.encode(&mut w);
        w.f64_array(&self.position_m);
        w.f64_array(&self.orientation_xyzw);
        w.finish()
    }
    pub fn decode(bytes: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(bytes)?;
        Ok(Self {
            header: Header::decode(&mut r)?,
            position_m: r.f64_array::<3>("pose.position")?,
            orientation_xyzw: r.f64_array::<4>("pose.orientation")?,
        })
    }
}

/// `std_msgs/Float64` (no header: its time is the MCAP log time).
pub fn encode_float64(value: f64) -> Vec<u8> {
    let mut w = CdrWriter::new();
    w.f64(value);
    w.finish()
}
pub fn decode_float64(bytes: &[u8]) -> Result<f64, CdrError> {
    CdrReader::new(bytes)?.f64("data")
}

/// `std_msgs/Float64MultiArray` with one dimension named `label`.
pub fn encode_float64_array(label: &str, values: &[f64]) -> Vec<u8> {
    let mut w = CdrWriter::new();
    w.u32(1); // layout.dim: one dimension
    w.string(label);
    w.u32(values.len() as u32); // size
    w.u32(values.len() as u32); // stride
    w.u32(0); // data_offset
    w.f64_sequence(values);
    w.finish()
}
pub fn decode_float64_array(bytes: &[u8]) -> Result<Vec<f64>, CdrError> {
    let mut r = CdrReader::new(bytes)?;
    let dims = r.u32("layout.dim")?;
    if dims > 64 {
        return Err(CdrError {
            field: "layout.dim",
            offset: 4,
            reason: "more than 64 dimensions",
        });
    }
    for _ in 0..dims {
        r.string("layout.dim.label")?;
        r.u32("layout.dim.size")?;
        r.u32("layout.dim.stride")?;
    }
    let offset = r.u32("layout.data_offset")? as usize;
    let data = r.f64_sequence("data")?;
    Ok(data.get(offset..).map(|d| d.to_vec()).unwrap_or_default())
}

/// `std_msgs/String`.
pub fn encode_string(value: &str) -> Vec<u8> {
    let mut w = CdrWriter::new();
    w.string(value);
    w.finish()
}
pub fn decode_string(bytes: &[u8]) -> Result<String, CdrError> {
    CdrReader::new(bytes)?.string("data")
}

/// One `geometry_msgs/TransformStamped`: `parent_T_child`.
#[derive(Clone, Debug, PartialEq)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub translation_m: [f64; 3],
    pub rotation_xyzw: [f64; 4],
}

/// `tf2_msgs/TFMessage`.
pub fn encode_tf(transforms: &[TransformStamped]) -> Vec<u8> {
    let mut w = CdrWriter::new();
    w.u32(transforms.len() as u32);
    for t in transforms {
        t.header.encode(&mut w);
        w.string(&t.child_frame_id);
        w.f64_array(&t.translation_m);
        w.f64_array(&t.rotation_xyzw);
    }
    w.finish()
}
pub fn decode_tf(bytes: &[u8]) -> Result<Vec<TransformStamped>, CdrError> {
    let mut r = CdrReader::new(bytes)?;
    let n = r.u32("transforms")? as usize;
    // Each transform is at least 64 bytes of doubles.
    if n > bytes.len() / 64 {
        return Err(CdrError {
            field: "transforms",
            offset: 4,
            reason: "sequence count exceeds the message",
        });
    }
    (0..n)
        .map(|_| {
            Ok(TransformStamped {
                header: Header::decode(&mut r)?,
                child_frame_id: r.string("child_frame_id")?,
                translation_m: r.f64_array::<3>("transform.translation")?,
                rotation_xyzw: r.f64_array::<4>("transform.rotation")?,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> Header {
        Header {
            stamp_ns: 1_700_000_000_123_456_789,
            frame_id: "base".into(),
        }
    }

    #[test]
    fn every_message_round_trips() {
        let image = CompressedImage {
            header: header(),
            format: "png".into(),
            data: &[1, 2, 3],
        };
        assert_eq!(CompressedImage::decode(&image.encode()).unwrap(), image);
        let info = CameraInfo {
            header: header(),
            height: 480,
            width: 640,
            distortion_model: "plumb_bob".into(),
            d: vec![0.1, -0.2, 0.0, 0.0, 0.01],
            k: [610.0, 0.0, 320.0, 0.0, 611.0, 240.0, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [
                610.0, 0.0, 320.0, 0.0, 0.0, 611.0, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
        };
        assert_eq!(CameraInfo::decode(&info.encode()).unwrap(), info);
        let joints = JointState {
            header: header(),
            name: vec!["fr3_joint1".into(), "fr3_joint2".into()],
            position: vec![0.1, -0.5],
            velocity: vec![],
            effort: vec![],
        };
        assert_eq!(JointState::decode(&joints.encode()).unwrap(), joints);
        let pose = PoseStamped {
            header: header(),
            position_m: [0.4, 0.0, 0.3],
            orientation_xyzw: [1.0, 0.0, 0.0, 0.0],
        };
        assert_eq!(PoseStamped::decode(&pose.encode()).unwrap(), pose);
        assert_eq!(decode_float64(&encode_float64(0.04)).unwrap(), 0.04);
        let action = [0.01, -0.02, 0.0, 0.1, 0.0, 0.0, 1.0];
        assert_eq!(
            decode_float64_array(&encode_float64_array("action", &action)).unwrap(),
            action
        );
        assert_eq!(decode_string(&encode_string("pick")).unwrap(), "pick");
        let tf = vec![TransformStamped {
            header: header(),
            child_frame_id: "camera_optical".into(),
            translation_m: [1.0, 0.0, 0.5],
            rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
        }];
        assert_eq!(decode_tf(&encode_tf(&tf)).unwrap(), tf);
    }

    #[test]
    fn pose_stamped_bytes_follow_cdr_alignment() {
        // Header: 4 + 4 + (4 + "base\0" = 9) = 17 bytes after the encapsulation, padded to 24
        // for the first float64; 7 doubles follow: 4 + 24 + 56 = 84 bytes in all.
        let pose = PoseStamped {
            header: header(),
            position_m: [0.0; 3],
            orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
        };
        let bytes = pose.encode();
        assert_eq!(bytes.len(), 84);
        assert_eq!(&bytes[76..84], &1.0f64.to_le_bytes());
    }

    #[test]
    fn schema_texts_name_their_dependencies() {
        let text = Ros2Type::PoseStamped.schema_text();
        assert!(text.starts_with("std_msgs/Header header\ngeometry_msgs/Pose pose\n"));
        assert!(text.contains("\nMSG: geometry_msgs/Quaternion\nfloat64 x 0\n"));
        assert!(text.contains("\nMSG: builtin_interfaces/Time\nint32 sec\n"));
    }
}
