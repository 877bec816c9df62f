//! `ros2msg` schema texts: each type's `.msg` definition followed by its
//! dependencies, separated as the MCAP ROS 2 profile specifies (a line of 80 `=`
//! and `MSG: pkg/Type`). Comments of the upstream definitions are left out.

/// A message type's full ROS 2 name and its `ros2msg` schema text.
#[derive(Clone, Copy, Debug)]
pub struct Schema {
    pub name: &'static str,
    pub text: &'static str,
}

macro_rules! sep {
    ($name:literal) => {
        concat!(
            "================================================================================\nMSG: ",
            $name,
            "\n"
        )
    };
}

macro_rules! header_deps {
    () => {
        concat!(
            sep!("std_msgs/Header"),
            "builtin_interfaces/Time stamp\nstring frame_id\n",
            sep!("builtin_interfaces/Time"),
            "int32 sec\nuint32 nanosec\n"
        )
    };
}

macro_rules! pose_deps {
    () => {
        concat!(
            sep!("geometry_msgs/Pose"),
            "Point position\nQuaternion orientation\n",
            sep!("geometry_msgs/Point"),
            "float64 x\nfloat64 y\nfloat64 z\n",
            sep!("geometry_msgs/Quaternion"),
            "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
        )
    };
}

pub const MAGNETIC_FIELD: Schema = Schema {
    name: "sensor_msgs/msg/MagneticField",
    text: concat!(
        "std_msgs/Header header\ngeometry_msgs/Vector3 magnetic_field\nfloat64[9] magnetic_field_covariance\n",
        header_deps!(),
        sep!("geometry_msgs/Vector3"),
        "float64 x\nfloat64 y\nfloat64 z\n"
    ),
};

pub const POSE_STAMPED: Schema = Schema {
    name: "geometry_msgs/msg/PoseStamped",
    text: concat!(
        "std_msgs/Header header\nPose pose\n",
        header_deps!(),
        pose_deps!()
    ),
};

pub const ODOMETRY: Schema = Schema {
    name: "nav_msgs/msg/Odometry",
    text: concat!(
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n",
        header_deps!(),
        sep!("geometry_msgs/PoseWithCovariance"),
        "Pose pose\nfloat64[36] covariance\n",
        pose_deps!(),
        sep!("geometry_msgs/TwistWithCovariance"),
        "Twist twist\nfloat64[36] covariance\n",
        sep!("geometry_msgs/Twist"),
        "Vector3 linear\nVector3 angular\n",
        sep!("geometry_msgs/Vector3"),
        "float64 x\nfloat64 y\nfloat64 z\n"
    ),
};

pub const JOINT_STATE: Schema = Schema {
    name: "sensor_msgs/msg/JointState",
    text: concat!(
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
        header_deps!()
    ),
};

macro_rules! multi_array_deps {
    () => {
        concat!(
            sep!("std_msgs/MultiArrayLayout"),
            "MultiArrayDimension[] dim\nuint32 data_offset\n",
            sep!("std_msgs/MultiArrayDimension"),
            "string label\nuint32 size\nuint32 stride\n"
        )
    };
}

pub const FLOAT64_MULTI_ARRAY: Schema = Schema {
    name: "std_msgs/msg/Float64MultiArray",
    text: concat!(
        "MultiArrayLayout layout\nfloat64[] data\n",
        multi_array_deps!()
    ),
};

pub const FLOAT32_MULTI_ARRAY: Schema = Schema {
    name: "std_msgs/msg/Float32MultiArray",
    text: concat!(
        "MultiArrayLayout layout\nfloat32[] data\n",
        multi_array_deps!()
    ),
};

pub const TF_MESSAGE: Schema = Schema {
    name: "tf2_msgs/msg/TFMessage",
    text: concat!(
        "geometry_msgs/TransformStamped[] transforms\n",
        sep!("geometry_msgs/TransformStamped"),
        "std_msgs/Header header\nstring child_frame_id\nTransform transform\n",
        header_deps!(),
        sep!("geometry_msgs/Transform"),
        "Vector3 translation\nQuaternion rotation\n",
        sep!("geometry_msgs/Vector3"),
        "float64 x\nfloat64 y\nfloat64 z\n",
        sep!("geometry_msgs/Quaternion"),
        "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
    ),
};

pub const MAGNETOMETER_CALIBRATION: Schema = Schema {
    name: "magsim_msgs/msg/MagnetometerCalibration",
    text: "string frame_id\nfloat64[9] c\nfloat64[3] b\n",
};

pub const ESTIMATOR_DIAGNOSTICS: Schema = Schema {
    name: "magsim_msgs/msg/EstimatorDiagnostics",
    text: concat!(
        "std_msgs/Header header\nstring method\nfloat64 frame_ms\nfloat64 residual_ut\nuint32 skipped_readings\nfloat64[2] gradient_ut_per_m\nfloat64[2] weakest_direction\nfloat64[2] information_per_m2\nfloat64 yaw_gradient_ut_per_rad\nuint8 suppressed_directions\nbool degenerate\nstring state\nfloat64 consistency\nfloat64 residual_sigma_ut\nuint8 off_map_sensors\n",
        header_deps!()
    ),
};

pub const OCCUPANCY_GRID: Schema = Schema {
    name: "nav_msgs/msg/OccupancyGrid",
    text: concat!(
        "std_msgs/Header header\nMapMetaData info\nint8[] data\n",
        header_deps!(),
        sep!("nav_msgs/MapMetaData"),
        "builtin_interfaces/Time map_load_time\nfloat32 resolution\nuint32 width\nuint32 height\ngeometry_msgs/Pose origin\n",
        pose_deps!()
    ),
};

pub const PATH: Schema = Schema {
    name: "nav_msgs/msg/Path",
    text: concat!(
        "std_msgs/Header header\ngeometry_msgs/PoseStamped[] poses\n",
        header_deps!(),
        sep!("geometry_msgs/PoseStamped"),
        "std_msgs/Header header\nPose pose\n",
        pose_deps!()
    ),
};

pub const TRAJECTORY_ERROR: Schema = Schema {
    name: "magsim_msgs/msg/TrajectoryError",
    text: concat!(
        "std_msgs/Header header\nfloat64 roslac_m\nfloat64 rbpf_m\nfloat64 pf_m\n",
        header_deps!()
    ),
};
