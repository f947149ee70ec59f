"""A rig's recording of an experiment, as the official ROS 2 writer makes it: joint
angles and torques (sensor_msgs/JointState) at every step and the tip IMU's
(acc_n, acc_t) (sensor_msgs/Imu) at a lower rate, with the fields ``cosim identify
--from-trace`` takes (``FIELDS``)."""
from mcap_ros2.writer import Writer

_TIME = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
_HEADER = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
_SEP = "=" * 80 + "\n"
JOINT_STATE = ("std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n"
               "float64[] effort\n" + _SEP + _HEADER + _SEP + _TIME)
IMU = ("std_msgs/Header header\ngeometry_msgs/Quaternion orientation\n"
       "float64[9] orientation_covariance\ngeometry_msgs/Vector3 angular_velocity\n"
       "float64[9] angular_velocity_covariance\ngeometry_msgs/Vector3 linear_acceleration\n"
       "float64[9] linear_acceleration_covariance\n" + _SEP + _HEADER + _SEP + _TIME + _SEP
       + "MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n" + _SEP
       + "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n")
FIELDS = ["--excite", "/joint_states:effort[0]", "/joint_states:effort[1]",
          "--accelerations", "/imu:linear_acceleration.x", "/imu:linear_acceleration.y",
          "--rotate-by", "/joint_states:position[0]", "/joint_states:position[1]"]
IMU_EVERY = 10  # the IMU at 1 kHz, the joints at 10 kHz


def header(k, ts, t0_ns=1_700_000_000_000_000_000):
    ns = t0_ns + int(round(k * ts * 1e9))
    return {"stamp": {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}, "frame_id": "arm"}


def write_recording(path, record, jitter_at=None, imu_every=IMU_EVERY):
    """The experiment as a rig would record it: joint angles and torques (JointState) at
    every step, the tip IMU's (acc_n, acc_t) (Imu) at every ``imu_every``-th; the step
    ``jitter_at`` (optional) stamped 0.2 steps late."""
    out = record.outputs
    with open(path, "wb") as f:
        writer = Writer(f)
        joints = writer.register_msgdef("sensor_msgs/msg/JointState", JOINT_STATE)
        imu = writer.register_msgdef("sensor_msgs/msg/Imu", IMU)
        zeros9 = [0.0] * 9
        for k in range(len(record.time)):
            stamp = header(k + (0.2 if k == jitter_at else 0), record.ts)
            t_ns = stamp["stamp"]["sec"] * 1_000_000_000 + stamp["stamp"]["nanosec"]
            writer.write_message("/joint_states", joints, {
                "header": stamp, "name": ["shoulder", "elbow"],
                "position": [out["theta1"][k], out["theta2"][k]], "velocity": [],
                "effort": list(record.u[k])}, log_time=t_ns, publish_time=t_ns)
            if k % imu_every == 0:
                writer.write_message("/imu", imu, {
                    "header": stamp, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
                    "orientation_covariance": zeros9,
                    "angular_velocity": {"x": 0.0, "y": 0.0, "z": 0.0},
                    "angular_velocity_covariance": zeros9,
                    "linear_acceleration": {"x": out["acc_n"][k], "y": out["acc_t"][k], "z": 0.0},
                    "linear_acceleration_covariance": zeros9}, log_time=t_ns, publish_time=t_ns)
        writer.finish()
