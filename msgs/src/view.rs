//! Standard ROS 2 message types for the live view of the game: `visualization_msgs/MarkerArray`
//! and everything it contains, so RViz and Foxglove display fmrl's games with no fmrl-specific
//! plugin.
//!
//! Each type mirrors the ROS 2 **Kilted** definition (common_interfaces 5.5,
//! builtin_interfaces 2.3; the `.msg` files of the PyPI wheels `ros-visualization-msgs`,
//! `ros-std-msgs`, `ros-geometry-msgs`, `ros-sensor-msgs` and `ros-builtin-interfaces`) field
//! for field and in order, because ros2-client serialises by serde field order. [`schema`]
//! describes the Rust side with ROS type names, so a test can compare it with the official
//! parser's reading of those `.msg` files (`tests/interop/test_rclpy.py`), and an rclpy
//! subscriber decoding what fmrl publishes proves the wire layout.

use serde::{Deserialize, Serialize};

use crate::{ConstSpec, FieldSpec};

/// The description of one standard message type.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct StdSchema {
    /// ROS package, e.g. `visualization_msgs`.
    pub package: &'static str,
    /// Type name within the package, e.g. `Marker`.
    pub name: &'static str,
    /// Fields in serialisation order; nested types are written `package/Type`.
    pub fields: Vec<FieldSpec>,
    /// Constants in declaration order.
    pub constants: Vec<ConstSpec>,
}

/// A standard ROS 2 message type mirrored in this module.
pub trait StdMessage {
    /// ROS package of the type.
    const PACKAGE: &'static str;
    /// Type name within the package.
    const NAME: &'static str;
    /// The schema of the Rust type.
    fn schema() -> StdSchema;
    /// The type as ROS 2 tools name it, e.g. `visualization_msgs/msg/MarkerArray`.
    fn ros_type_name() -> String {
        format!("{}/msg/{}", Self::PACKAGE, Self::NAME)
    }
    /// The DDS type name ROS 2 uses, e.g. `visualization_msgs::msg::dds_::MarkerArray_`.
    fn dds_type_name() -> String {
        format!("{}::msg::dds_::{}_", Self::PACKAGE, Self::NAME)
    }
}

/// A field type as a `.msg` file writes it, packages included for nested types.
trait FieldType {
    fn field_type() -> String;
}

macro_rules! field_primitive {
    ($($rust:ty => $ros:literal),*) => {
        $(impl FieldType for $rust {
            fn field_type() -> String {
                $ros.to_string()
            }
        })*
    };
}
field_primitive!(bool => "bool", u8 => "uint8", i32 => "int32", u32 => "uint32", f32 => "float32", f64 => "float64", String => "string");

impl<T: FieldType> FieldType for Vec<T> {
    fn field_type() -> String {
        format!("{}[]", T::field_type())
    }
}

macro_rules! std_message {
    (
        $(#[$meta:meta])*
        $package:literal / $name:ident {
            consts { $($(#[$cmeta:meta])* $cname:ident : $cty:ty = $cval:expr => $cros:literal),* $(,)? }
            $($(#[$fmeta:meta])* $field:ident : $fty:ty),* $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
        pub struct $name {
            $($(#[$fmeta])* pub $field: $fty,)*
        }

        impl $name {
            $($(#[$cmeta])* pub const $cname: $cty = $cval;)*
        }

        impl FieldType for $name {
            fn field_type() -> String {
                concat!($package, "/", stringify!($name)).to_string()
            }
        }

        impl StdMessage for $name {
            const PACKAGE: &'static str = $package;
            const NAME: &'static str = stringify!($name);
            fn schema() -> StdSchema {
                StdSchema {
                    package: $package,
                    name: stringify!($name),
                    fields: vec![$(FieldSpec { name: stringify!($field).trim_start_matches("r#"), ros_type: <$fty as FieldType>::field_type() }),*],
                    constants: vec![$(ConstSpec { name: stringify!($cname), ros_type: $cros, value: $cval.to_string() }),*],
                }
            }
        }
    };
}

std_message! {
    /// `builtin_interfaces/Time`: a point in time since the Unix epoch.
    #[derive(Copy, Default, Eq)]
    "builtin_interfaces" / Time {
        consts {}
        /// Whole seconds.
        sec: i32,
        /// Nanoseconds within the second, below 1e9.
        nanosec: u32,
    }
}

impl Time {
    /// The time `since_epoch` after the Unix epoch (saturating at the largest `sec`).
    pub fn from_since_epoch(since_epoch: std::time::Duration) -> Time {
        Time {
            sec: i32::try_from(since_epoch.as_secs()).unwrap_or(i32::MAX),
            nanosec: since_epoch.subsec_nanos(),
        }
    }

    /// The system clock now (the epoch if the clock is set before it).
    pub fn now() -> Time {
        let since =
            std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
        Time::from_since_epoch(since)
    }
}

std_message! {
    /// `builtin_interfaces/Duration`: a span of time.
    #[derive(Copy, Default, Eq)]
    "builtin_interfaces" / Duration {
        consts {}
        /// Whole seconds.
        sec: i32,
        /// Nanoseconds added to `sec`, below 1e9.
        nanosec: u32,
    }
}

impl From<std::time::Duration> for Duration {
    /// Saturates at the largest `sec`.
    fn from(d: std::time::Duration) -> Duration {
        Duration { sec: i32::try_from(d.as_secs()).unwrap_or(i32::MAX), nanosec: d.subsec_nanos() }
    }
}

std_message! {
    /// `std_msgs/Header`: when and in which coordinate frame.
    #[derive(Default)]
    "std_msgs" / Header {
        consts {}
        /// Time of the data.
        stamp: Time,
        /// Coordinate frame of the data.
        frame_id: String,
    }
}

std_message! {
    /// `std_msgs/ColorRGBA`: a colour, each component in `[0, 1]`.
    #[derive(Copy, Default)]
    "std_msgs" / ColorRGBA {
        consts {}
        /// Red.
        r: f32,
        /// Green.
        g: f32,
        /// Blue.
        b: f32,
        /// Opacity (0 is invisible).
        a: f32,
    }
}

std_message! {
    /// `geometry_msgs/Point`: a position.
    #[derive(Copy, Default)]
    "geometry_msgs" / Point {
        consts {}
        /// x.
        x: f64,
        /// y.
        y: f64,
        /// z.
        z: f64,
    }
}

std_message! {
    /// `geometry_msgs/Quaternion`: an orientation. The default is the identity (`w = 1`), as
    /// in the `.msg` file's default values.
    #[derive(Copy)]
    "geometry_msgs" / Quaternion {
        consts {}
        /// x.
        x: f64,
        /// y.
        y: f64,
        /// z.
        z: f64,
        /// w.
        w: f64,
    }
}

impl Default for Quaternion {
    fn default() -> Self {
        Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }
    }
}

std_message! {
    /// `geometry_msgs/Pose`: a position and an orientation.
    #[derive(Copy, Default)]
    "geometry_msgs" / Pose {
        consts {}
        /// Position.
        position: Point,
        /// Orientation.
        orientation: Quaternion,
    }
}

std_message! {
    /// `geometry_msgs/Vector3`: a free vector (for markers, the size along each axis).
    #[derive(Copy, Default)]
    "geometry_msgs" / Vector3 {
        consts {}
        /// x.
        x: f64,
        /// y.
        y: f64,
        /// z.
        z: f64,
    }
}

std_message! {
    /// `sensor_msgs/CompressedImage`: an encoded image (a marker's texture; empty when unused).
    #[derive(Default)]
    "sensor_msgs" / CompressedImage {
        consts {}
        /// Acquisition time and frame.
        header: Header,
        /// Encoding, e.g. `png`.
        format: String,
        /// The encoded image.
        #[serde(with = "crate::octets")]
        data: Vec<u8>,
    }
}

std_message! {
    /// `visualization_msgs/UVCoordinate`: a texture coordinate.
    #[derive(Copy, Default)]
    "visualization_msgs" / UVCoordinate {
        consts {}
        /// u.
        u: f32,
        /// v.
        v: f32,
    }
}

std_message! {
    /// `visualization_msgs/MeshFile`: a mesh sent inline (empty when unused).
    #[derive(Default)]
    "visualization_msgs" / MeshFile {
        consts {}
        /// File name, whose extension tells the format.
        filename: String,
        /// The file's bytes.
        #[serde(with = "crate::octets")]
        data: Vec<u8>,
    }
}

std_message! {
    /// `visualization_msgs/Marker`: one shape for RViz or Foxglove. A viewer keeps one marker per
    /// `(ns, id)` and replaces it when a marker with the same pair arrives.
    #[derive(Default)]
    "visualization_msgs" / Marker {
        consts {
            /// An arrow.
            ARROW: i32 = 0 => "int32",
            /// A box of size `scale`.
            CUBE: i32 = 1 => "int32",
            /// An ellipsoid of diameters `scale`.
            SPHERE: i32 = 2 => "int32",
            /// A cylinder.
            CYLINDER: i32 = 3 => "int32",
            /// Lines joining consecutive `points`, `scale.x` wide.
            LINE_STRIP: i32 = 4 => "int32",
            /// Lines between pairs of `points`.
            LINE_LIST: i32 = 5 => "int32",
            /// A box at each of `points`.
            CUBE_LIST: i32 = 6 => "int32",
            /// A sphere at each of `points`.
            SPHERE_LIST: i32 = 7 => "int32",
            /// A point at each of `points`.
            POINTS: i32 = 8 => "int32",
            /// `text`, facing the viewer.
            TEXT_VIEW_FACING: i32 = 9 => "int32",
            /// The mesh of `mesh_resource` or `mesh_file`.
            MESH_RESOURCE: i32 = 10 => "int32",
            /// Triangles from consecutive triples of `points`.
            TRIANGLE_LIST: i32 = 11 => "int32",
            /// Arrows joining consecutive `points`.
            ARROW_STRIP: i32 = 12 => "int32",
            /// Add the marker, or replace the one with the same `(ns, id)`.
            ADD: i32 = 0 => "int32",
            /// The same as ADD.
            MODIFY: i32 = 0 => "int32",
            /// Remove the marker with this `(ns, id)`.
            DELETE: i32 = 2 => "int32",
            /// Remove every marker (of `ns`, if set).
            DELETEALL: i32 = 3 => "int32",
        }
        /// Stamp and frame of `pose` and `points`.
        header: Header,
        /// Namespace; with `id`, the marker's identity.
        ns: String,
        /// Identity within `ns`.
        id: i32,
        /// One of the shape constants (`type` in ROS; serde drops the `r#`).
        r#type: i32,
        /// ADD, DELETE or DELETEALL.
        action: i32,
        /// Where the shape is, in `header.frame_id`.
        pose: Pose,
        /// Size (meaning depends on the type; 1 is 1 m).
        scale: Vector3,
        /// Colour of the whole marker.
        color: ColorRGBA,
        /// How long the viewer keeps the marker without an update (0: forever).
        lifetime: Duration,
        /// Whether the marker follows its frame as that frame moves.
        frame_locked: bool,
        /// Points of the list and strip types, relative to `pose`.
        points: Vec<Point>,
        /// Per-point colours (empty: `color` for all).
        colors: Vec<ColorRGBA>,
        /// Texture resource URI.
        texture_resource: String,
        /// Inline texture.
        texture: CompressedImage,
        /// Texture coordinates per point.
        uv_coordinates: Vec<UVCoordinate>,
        /// Text of TEXT_VIEW_FACING.
        text: String,
        /// Mesh resource URI of MESH_RESOURCE.
        mesh_resource: String,
        /// Inline mesh of MESH_RESOURCE.
        mesh_file: MeshFile,
        /// Whether a mesh uses its own materials.
        mesh_use_embedded_materials: bool,
    }
}

std_message! {
    /// `visualization_msgs/MarkerArray`: markers drawn together.
    #[derive(Default)]
    "visualization_msgs" / MarkerArray {
        consts {}
        /// The markers.
        markers: Vec<Marker>,
    }
}

std_message! {
    /// `rosgraph_msgs/Clock`: simulated time, published on `/clock` by the player.
    #[derive(Copy, Default, Eq)]
    "rosgraph_msgs" / Clock {
        consts {}
        /// The current time.
        clock: Time,
    }
}

/// Every type of this module, nested types before the types that contain them.
pub fn schema() -> Vec<StdSchema> {
    vec![
        Time::schema(),
        Duration::schema(),
        Header::schema(),
        ColorRGBA::schema(),
        Point::schema(),
        Quaternion::schema(),
        Pose::schema(),
        Vector3::schema(),
        CompressedImage::schema(),
        UVCoordinate::schema(),
        MeshFile::schema(),
        Marker::schema(),
        MarkerArray::schema(),
        Clock::schema(),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn type_names_follow_ros2() {
        assert_eq!(MarkerArray::dds_type_name(), "visualization_msgs::msg::dds_::MarkerArray_");
        assert_eq!(MarkerArray::ros_type_name(), "visualization_msgs/msg/MarkerArray");
        assert_eq!(Header::dds_type_name(), "std_msgs::msg::dds_::Header_");
        assert_eq!(MarkerArray::schema().fields[0].ros_type, "visualization_msgs/Marker[]");
    }

    #[test]
    fn marker_fields_are_the_kilted_ones_in_order() {
        let fields: Vec<(&str, String)> =
            Marker::schema().fields.into_iter().map(|f| (f.name, f.ros_type)).collect();
        let expected = [
            ("header", "std_msgs/Header"),
            ("ns", "string"),
            ("id", "int32"),
            ("type", "int32"),
            ("action", "int32"),
            ("pose", "geometry_msgs/Pose"),
            ("scale", "geometry_msgs/Vector3"),
            ("color", "std_msgs/ColorRGBA"),
            ("lifetime", "builtin_interfaces/Duration"),
            ("frame_locked", "bool"),
            ("points", "geometry_msgs/Point[]"),
            ("colors", "std_msgs/ColorRGBA[]"),
            ("texture_resource", "string"),
            ("texture", "sensor_msgs/CompressedImage"),
            ("uv_coordinates", "visualization_msgs/UVCoordinate[]"),
            ("text", "string"),
            ("mesh_resource", "string"),
            ("mesh_file", "visualization_msgs/MeshFile"),
            ("mesh_use_embedded_materials", "bool"),
        ];
        let expected: Vec<(&str, String)> =
            expected.iter().map(|(n, t)| (*n, t.to_string())).collect();
        assert_eq!(fields, expected);
    }
}
