//! The ROS 2 messages a rig records and a plan is replayed as, CDR-encoded: what each field is
//! is the ROS 2 definition's (`sensor_msgs`, `geometry_msgs`, `tf2_msgs`, `std_msgs`).

use crate::cdr::{CdrError, CdrReader, CdrWriter};

/// A message's time stamp, ns since the recording clock's epoch.
pub type Nanos = i64;

/// `std_msgs/Header`.
#[derive(Clone, Debug, PartialEq)]
pub struct Header {
    /// `stamp`, ns.
    pub stamp: Nanos,
    /// `frame_id`.
    pub frame_id: String,
}

impl Header {
    fn read(r: &mut CdrReader<'_>) -> Result<Header, CdrError> {
        let sec = r.i32()? as i64;
        let nanosec = r.u32()? as i64;
        Ok(Header {
            stamp: sec * 1_000_000_000 + nanosec,
            frame_id: r.string()?,
        })
    }

    fn write(&self, w: &mut CdrWriter) {
        w.i32(self.stamp.div_euclid(1_000_000_000) as i32);
        w.u32(self.stamp.rem_euclid(1_000_000_000) as u32);
        w.string(&self.frame_id);
    }
}

/// The stamp of a message that starts with a `std_msgs/Header` (images, camera infos, poses,
/// joint states), read without decoding the rest.
pub fn header_stamp(data: &[u8]) -> Result<Nanos, CdrError> {
    let mut r = CdrReader::new(data)?;
    let sec = r.i32()? as i64;
    let nanosec = r.u32()? as i64;
    Ok(sec * 1_000_000_000 + nanosec)
}

/// `sensor_msgs/Image`.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// Header.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Pixel encoding (`16UC1`, `rgb8`, `bgr8`, …).
    pub encoding: String,
    /// Whether multi-byte pixels are big-endian.
    pub is_bigendian: bool,
    /// Bytes a row.
    pub step: u32,
    /// Row-major pixels.
    pub data: Vec<u8>,
}

impl Image {
    /// ROS 2's type name.
    pub const TYPE: &'static str = "sensor_msgs/msg/Image";

    /// Decodes a CDR message.
    pub fn decode(data: &[u8]) -> Result<Image, CdrError> {
        let mut r = CdrReader::new(data)?;
        Ok(Image {
            header: Header::read(&mut r)?,
            height: r.u32()?,
            width: r.u32()?,
            encoding: r.string()?,
            is_bigendian: r.u8()? != 0,
            step: r.u32()?,
            data: r.bytes()?.to_vec(),
        })
    }

    /// Encodes as CDR.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        self.header.write(&mut w);
        w.u32(self.height);
        w.u32(self.width);
        w.string(&self.encoding);
        w.u8(self.is_bigendian as u8);
        w.u32(self.step);
        w.bytes(&self.data);
        w.finish()
    }
}

impl Image {
    /// The depth in a camera's units (`scale` per metre) as a frame set holds it; 32-bit
    /// metres are converted, no reading (NaN, 0) is 0.
    pub fn depth_units(&self, scale: f32) -> Result<Vec<u16>, String> {
        let im = self;
        let (w, h) = (im.width as usize, im.height as usize);
        let bpp = match im.encoding.as_str() {
            "16UC1" | "mono16" => 2,
            "32FC1" => 4,
            e => {
                return Err(format!(
                    "depth encoding `{e}` is not 16UC1, mono16 or 32FC1"
                ))
            }
        };
        let mut out = Vec::with_capacity(w * h);
        for row in im.pixel_rows(bpp)? {
            for px in row.chunks_exact(bpp) {
                out.push(if bpp == 2 {
                    let b = [px[0], px[1]];
                    if im.is_bigendian {
                        u16::from_be_bytes(b)
                    } else {
                        u16::from_le_bytes(b)
                    }
                } else {
                    let b = [px[0], px[1], px[2], px[3]];
                    let m = if im.is_bigendian {
                        f32::from_be_bytes(b)
                    } else {
                        f32::from_le_bytes(b)
                    };
                    // Metres to the camera's units; no reading where the sensor had none.
                    if m.is_finite() && m > 0.0 {
                        (m * scale).round().min(u16::MAX as f32) as u16
                    } else {
                        0
                    }
                });
            }
        }
        Ok(out)
    }

    /// Each row's pixel bytes (`width · bpp`, the row padding left out), once the data is
    /// checked to hold `height` rows of `step` bytes.
    fn pixel_rows(&self, bpp: usize) -> Result<impl Iterator<Item = &[u8]>, String> {
        let (w, h, step) = (
            self.width as usize,
            self.height as usize,
            self.step as usize,
        );
        if step == 0 || step < w * bpp || self.data.len() < step * h {
            return Err(format!(
                "{} bytes for {w}x{h} pixels at {step} bytes a row",
                self.data.len()
            ));
        }
        Ok(self
            .data
            .chunks(step)
            .take(h)
            .map(move |row| &row[..w * bpp]))
    }

    /// The colour as 8-bit RGB.
    pub fn rgb(&self) -> Result<Vec<[u8; 3]>, String> {
        let im = self;
        let (w, h) = (im.width as usize, im.height as usize);
        let (bpp, bgr) = match im.encoding.as_str() {
            "rgb8" => (3, false),
            "bgr8" => (3, true),
            "rgba8" => (4, false),
            "bgra8" => (4, true),
            e => {
                return Err(format!(
                    "colour encoding `{e}` is not rgb8, bgr8, rgba8 or bgra8"
                ))
            }
        };
        let mut out = Vec::with_capacity(w * h);
        for row in im.pixel_rows(bpp)? {
            for px in row.chunks_exact(bpp) {
                out.push(if bgr {
                    [px[2], px[1], px[0]]
                } else {
                    [px[0], px[1], px[2]]
                });
            }
        }
        Ok(out)
    }
}

/// `sensor_msgs/PointCloud2`.
#[derive(Clone, Debug, PartialEq)]
pub struct PointCloud2 {
    /// Header; `frame_id` is the frame the points are in.
    pub header: Header,
    /// Rows (1 for an unorganised cloud).
    pub height: u32,
    /// Points a row.
    pub width: u32,
    /// `(name, offset, datatype, count)` of each field.
    pub fields: Vec<(String, u32, u8, u32)>,
    /// Whether multi-byte values are big-endian.
    pub is_bigendian: bool,
    /// Bytes a point.
    pub point_step: u32,
    /// Bytes a row.
    pub row_step: u32,
    /// The points.
    pub data: Vec<u8>,
    /// Whether every point is finite.
    pub is_dense: bool,
}

/// `sensor_msgs/PointField`'s FLOAT32.
pub const FLOAT32: u8 = 7;
/// `sensor_msgs/PointField`'s UINT32.
pub const UINT32: u8 = 6;

impl PointCloud2 {
    /// ROS 2's type name.
    pub const TYPE: &'static str = "sensor_msgs/msg/PointCloud2";

    /// Decodes a CDR message.
    pub fn decode(data: &[u8]) -> Result<PointCloud2, CdrError> {
        let mut r = CdrReader::new(data)?;
        let header = Header::read(&mut r)?;
        let (height, width) = (r.u32()?, r.u32()?);
        let n = r.len(13)?;
        let fields = (0..n)
            .map(|_| Ok((r.string()?, r.u32()?, r.u8()?, r.u32()?)))
            .collect::<Result<_, CdrError>>()?;
        Ok(PointCloud2 {
            header,
            height,
            width,
            fields,
            is_bigendian: r.u8()? != 0,
            point_step: r.u32()?,
            row_step: r.u32()?,
            data: r.bytes()?.to_vec(),
            is_dense: r.u8()? != 0,
        })
    }

    /// Encodes as CDR.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        self.header.write(&mut w);
        w.u32(self.height);
        w.u32(self.width);
        w.u32(self.fields.len() as u32);
        for (name, offset, datatype, count) in &self.fields {
            w.string(name);
            w.u32(*offset);
            w.u8(*datatype);
            w.u32(*count);
        }
        w.u8(self.is_bigendian as u8);
        w.u32(self.point_step);
        w.u32(self.row_step);
        w.bytes(&self.data);
        w.u8(self.is_dense as u8);
        w.finish()
    }

    /// The points projected into a `width` × `height` pinhole image (intrinsics in pixels, the
    /// points in the camera's optical frame): depth in units of `scale` per metre (the nearest
    /// point of a pixel wins; 0 where none falls) and colour from the `rgb` field (packed
    /// `0x00RRGGBB` as a FLOAT32 or UINT32).
    pub fn project(
        &self,
        [width, height]: [u32; 2],
        [fx, fy, cx, cy]: [f32; 4],
        scale: f32,
    ) -> Result<(Vec<u16>, Vec<[u8; 3]>), String> {
        let field = |name: &str| {
            self.fields
                .iter()
                .find(|f| f.0 == name)
                .ok_or_else(|| format!("has no `{name}` field (it has {:?})", self.fields))
        };
        let [x, y, z] = ["x", "y", "z"].map(field);
        let (x, y, z, rgb) = (x?, y?, z?, field("rgb")?);
        for f in [x, y, z] {
            if f.2 != FLOAT32 {
                return Err(format!("field `{}` is of type {}, not FLOAT32", f.0, f.2));
            }
        }
        if rgb.2 != FLOAT32 && rgb.2 != UINT32 {
            return Err(format!(
                "field `rgb` is of type {}, not a packed 32-bit colour",
                rgb.2
            ));
        }
        let step = self.point_step as usize;
        let points = self.width as usize * self.height as usize;
        if step < 16 || self.data.len() < points * step.min(self.row_step.max(1) as usize) {
            return Err(format!(
                "{} bytes for {points} points of {step} bytes",
                self.data.len()
            ));
        }
        let word = |p: &[u8], offset: u32| -> Option<[u8; 4]> {
            let o = offset as usize;
            let mut b: [u8; 4] = p.get(o..o + 4)?.try_into().ok()?;
            if self.is_bigendian {
                b.reverse();
            }
            Some(b)
        };
        let (w, h) = (width as usize, height as usize);
        let mut depth = vec![0u16; w * h];
        let mut color = vec![[0u8; 3]; w * h];
        let row = self.row_step as usize;
        for r in 0..self.height as usize {
            for c in 0..self.width as usize {
                let start = r * row + c * step;
                let Some(p) = self.data.get(start..start + step) else {
                    return Err(format!("point {r}, {c} lies past the data"));
                };
                let get = |f: &(String, u32, u8, u32)| word(p, f.1).map(f32::from_le_bytes);
                let (Some(px), Some(py), Some(pz)) = (get(x), get(y), get(z)) else {
                    return Err(format!("a field lies past the {step}-byte point"));
                };
                if !(px.is_finite() && py.is_finite() && pz.is_finite() && pz > 0.0) {
                    continue;
                }
                let u = (fx * px / pz + cx).round();
                let v = (fy * py / pz + cy).round();
                if u < 0.0 || v < 0.0 || u >= width as f32 || v >= height as f32 {
                    continue;
                }
                let i = v as usize * w + u as usize;
                let d = (pz * scale).round().min(u16::MAX as f32) as u16;
                if depth[i] == 0 || d < depth[i] {
                    depth[i] = d;
                    let packed = u32::from_le_bytes(word(p, rgb.1).unwrap_or_default());
                    color[i] = [(packed >> 16) as u8, (packed >> 8) as u8, packed as u8];
                }
            }
        }
        Ok((depth, color))
    }
}

/// `sensor_msgs/CameraInfo`, the fields a pinhole camera needs.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraInfo {
    /// Header.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// `distortion_model`.
    pub distortion_model: String,
    /// `d`: the distortion coefficients.
    pub d: Vec<f64>,
    /// `k`: the row-major intrinsic matrix.
    pub k: [f64; 9],
    /// `r`: the rectification rotation.
    pub r: [f64; 9],
    /// `p`: the projection matrix.
    pub p: [f64; 12],
}

impl CameraInfo {
    /// ROS 2's type name.
    pub const TYPE: &'static str = "sensor_msgs/msg/CameraInfo";

    /// Decodes a CDR message (binning and region of interest are read past).
    pub fn decode(data: &[u8]) -> Result<CameraInfo, CdrError> {
        let mut r = CdrReader::new(data)?;
        Ok(CameraInfo {
            header: Header::read(&mut r)?,
            height: r.u32()?,
            width: r.u32()?,
            distortion_model: r.string()?,
            d: r.f64s()?,
            k: r.f64_array()?,
            r: r.f64_array()?,
            p: r.f64_array()?,
        })
    }

    /// Encodes as CDR, with no binning and the full image as the region of interest.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        self.header.write(&mut w);
        w.u32(self.height);
        w.u32(self.width);
        w.string(&self.distortion_model);
        w.f64s(&self.d);
        for v in self.k.iter().chain(&self.r).chain(&self.p) {
            w.f64(*v);
        }
        // binning_x, binning_y, roi {x_offset, y_offset, height, width, do_rectify}.
        for v in [0, 0, 0, 0, 0, 0] {
            w.u32(v);
        }
        w.u8(0);
        w.finish()
    }
}

/// A position and a unit quaternion `[x, y, z, qw, qx, qy, qz]`, as `geometry_msgs/Pose`
/// and `geometry_msgs/Transform` hold them.
pub type PoseArray = [f64; 7];

fn read_pose(r: &mut CdrReader<'_>) -> Result<PoseArray, CdrError> {
    let [x, y, z, qx, qy, qz, qw] = r.f64_array::<7>()?;
    Ok([x, y, z, qw, qx, qy, qz])
}

fn write_pose(w: &mut CdrWriter, p: &PoseArray) {
    let [x, y, z, qw, qx, qy, qz] = *p;
    for v in [x, y, z, qx, qy, qz, qw] {
        w.f64(v);
    }
}

/// `geometry_msgs/PoseStamped`.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseStamped {
    /// Header; `frame_id` is the frame the pose is in.
    pub header: Header,
    /// The pose.
    pub pose: PoseArray,
}

impl PoseStamped {
    /// ROS 2's type name.
    pub const TYPE: &'static str = "geometry_msgs/msg/PoseStamped";

    /// Decodes a CDR message.
    pub fn decode(data: &[u8]) -> Result<PoseStamped, CdrError> {
        let mut r = CdrReader::new(data)?;
        Ok(PoseStamped {
            header: Header::read(&mut r)?,
            pose: read_pose(&mut r)?,
        })
    }

    /// Encodes as CDR.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        self.header.write(&mut w);
        write_pose(&mut w, &self.pose);
        w.finish()
    }
}

/// `geometry_msgs/TransformStamped`.
#[derive(Clone, Debug, PartialEq)]
pub struct TransformStamped {
    /// Header; `frame_id` is the parent frame.
    pub header: Header,
    /// `child_frame_id`.
    pub child_frame_id: String,
    /// `parent_from_child`.
    pub transform: PoseArray,
}

/// `tf2_msgs/TFMessage`.
#[derive(Clone, Debug, PartialEq)]
pub struct TfMessage {
    /// `transforms`.
    pub transforms: Vec<TransformStamped>,
}

impl TfMessage {
    /// ROS 2's type name.
    pub const TYPE: &'static str = "tf2_msgs/msg/TFMessage";

    /// Decodes a CDR message.
    pub fn decode(data: &[u8]) -> Result<TfMessage, CdrError> {
        let mut r = CdrReader::new(data)?;
        let n = r.len(80)?;
        let transforms = (0..n)
            .map(|_| {
                Ok(TransformStamped {
                    header: Header::read(&mut r)?,
                    child_frame_id: r.string()?,
                    transform: read_pose(&mut r)?,
                })
            })
            .collect::<Result<_, CdrError>>()?;
        Ok(TfMessage { transforms })
    }

    /// Encodes as CDR.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        w.u32(self.transforms.len() as u32);
        for t in &self.transforms {
            t.header.write(&mut w);
            w.string(&t.child_frame_id);
            write_pose(&mut w, &t.transform);
        }
        w.finish()
    }
}

/// `sensor_msgs/JointState`.
#[derive(Clone, Debug, PartialEq)]
pub struct JointState {
    /// Header.
    pub header: Header,
    /// Joint names.
    pub name: Vec<String>,
    /// Positions (m for prismatic joints).
    pub position: Vec<f64>,
    /// Velocities.
    pub velocity: Vec<f64>,
    /// Efforts.
    pub effort: Vec<f64>,
}

impl JointState {
    /// ROS 2's type name.
    pub const TYPE: &'static str = "sensor_msgs/msg/JointState";

    /// Decodes a CDR message.
    pub fn decode(data: &[u8]) -> Result<JointState, CdrError> {
        let mut r = CdrReader::new(data)?;
        let header = Header::read(&mut r)?;
        let n = r.len(5)?;
        let name = (0..n).map(|_| r.string()).collect::<Result<_, _>>()?;
        Ok(JointState {
            header,
            name,
            position: r.f64s()?,
            velocity: r.f64s()?,
            effort: r.f64s()?,
        })
    }

    /// Encodes as CDR.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        self.header.write(&mut w);
        w.u32(self.name.len() as u32);
        for n in &self.name {
            w.string(n);
        }
        w.f64s(&self.position);
        w.f64s(&self.velocity);
        w.f64s(&self.effort);
        w.finish()
    }
}

/// `std_msgs/Float64`.
pub struct Float64;

impl Float64 {
    /// ROS 2's type name.
    pub const TYPE: &'static str = "std_msgs/msg/Float64";

    /// Decodes a CDR message.
    pub fn decode(data: &[u8]) -> Result<f64, CdrError> {
        CdrReader::new(data)?.f64()
    }

    /// Encodes as CDR.
    pub fn encode(v: f64) -> Vec<u8> {
        let mut w = CdrWriter::new();
        w.f64(v);
        w.finish()
    }
}

/// The `ros2msg` definition of each type written, so that Foxglove and `ros2 bag` can show the
/// messages.
pub fn definition(type_name: &str) -> String {
    const HEADER: &str = "================================================================================\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n================================================================================\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";
    const POSE: &str = "================================================================================\nMSG: geometry_msgs/Pose\nPoint position\nQuaternion orientation\n================================================================================\nMSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n================================================================================\nMSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n";
    match type_name {
        Image::TYPE => ["std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n", HEADER].concat(),
        PoseStamped::TYPE => ["std_msgs/Header header\ngeometry_msgs/Pose pose\n", HEADER, POSE].concat(),
        JointState::TYPE => ["std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n", HEADER].concat(),
        CameraInfo::TYPE => ["std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nsensor_msgs/RegionOfInterest roi\n", HEADER, "================================================================================\nMSG: sensor_msgs/RegionOfInterest\nuint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n"].concat(),
        Float64::TYPE => "float64 data\n".into(),
        TfMessage::TYPE => [
            "geometry_msgs/TransformStamped[] transforms\n================================================================================\nMSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\nTransform transform\n",
            HEADER,
            "================================================================================\nMSG: geometry_msgs/Transform\nVector3 translation\nQuaternion rotation\n================================================================================\nMSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n================================================================================\nMSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
        ]
        .concat(),
        _ => String::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(stamp: Nanos) -> Header {
        Header {
            stamp,
            frame_id: "cam0_color_optical_frame".into(),
        }
    }

    #[test]
    fn messages_round_trip_through_cdr() {
        let image = Image {
            header: header(1_700_000_000_123_456_789),
            height: 2,
            width: 3,
            encoding: "16UC1".into(),
            is_bigendian: false,
            step: 6,
            data: (0..12).collect(),
        };
        let bytes = image.encode();
        assert_eq!(Image::decode(&bytes).unwrap(), image);
        assert_eq!(header_stamp(&bytes).unwrap(), image.header.stamp);
        let info = CameraInfo {
            header: header(-5),
            height: 480,
            width: 848,
            distortion_model: "plumb_bob".into(),
            d: vec![0.0; 5],
            k: [600.0, 0.0, 424.0, 0.0, 600.0, 240.0, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [
                600.0, 0.0, 424.0, 0.0, 0.0, 600.0, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
        };
        assert_eq!(CameraInfo::decode(&info.encode()).unwrap(), info);
        let pose = PoseStamped {
            header: header(3),
            pose: [0.1, -0.2, 0.3, 0.5, 0.5, -0.5, 0.5],
        };
        assert_eq!(PoseStamped::decode(&pose.encode()).unwrap(), pose);
        let tf = TfMessage {
            transforms: vec![TransformStamped {
                header: header(4),
                child_frame_id: "panda_hand_tcp".into(),
                transform: [1.0, 2.0, 3.0, 1.0, 0.0, 0.0, 0.0],
            }],
        };
        assert_eq!(TfMessage::decode(&tf.encode()).unwrap(), tf);
        let joints = JointState {
            header: header(5),
            name: vec!["panda_finger_joint1".into(), "panda_finger_joint2".into()],
            position: vec![0.02, 0.02],
            velocity: vec![],
            effort: vec![],
        };
        assert_eq!(JointState::decode(&joints.encode()).unwrap(), joints);
        assert_eq!(Float64::decode(&Float64::encode(0.04)).unwrap(), 0.04);
    }

    #[test]
    fn a_truncated_message_is_an_error_not_a_panic() {
        let pose = PoseStamped {
            header: header(3),
            pose: [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
        }
        .encode();
        for cut in 0..pose.len() {
            assert!(PoseStamped::decode(&pose[..cut]).is_err(), "cut at {cut}");
        }
    }
}
