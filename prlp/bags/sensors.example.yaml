# Sensors file: which topic of a drive recording plays which role (prlp ingest --sensors FILE).
# Every key is validated (prlp/bags/sensors.py): an unknown key is an error naming it.
# Every role is optional, but perception needs a LiDAR or a camera (camera_image + camera_info),
# and ego motion needs odometry, or gps (+ imu for heading). Without a sensors file, topics are
# picked by message type.

lidar: /velodyne_points                      # sensor_msgs/PointCloud2 (fields x, y, z [, intensity]; any layout)
camera_image: /camera/image_raw/compressed   # sensor_msgs/Image (bgr8/rgb8/mono8/...) or CompressedImage
camera_info: /camera/camera_info             # sensor_msgs/CameraInfo of that camera (P, else K, is used)
odometry: /odom                              # nav_msgs/Odometry: pose of base_frame in the odometry frame
# gps: /fix                                  # sensor_msgs/NavSatFix: ego motion when there is no odometry
# imu: /imu/data                             # sensor_msgs/Imu: heading and yaw rate with gps
detections: /detections                      # vision_msgs/Detection2DArray: recorded 2D detections (optional)
tf_static: /tf_static                        # static transforms (sensor extrinsics)
base_frame: base_link                        # vehicle frame: origin rear-axle midpoint, x forward, y left, z up

# Extrinsics used when /tf_static has no chain from a sensor's frame_id to base_frame:
# pose of the sensor frame in base_frame, xyz in metres and rpy (roll, pitch, yaw, rad; ROS
# convention R = Rz(yaw) Ry(pitch) Rx(roll)) or quaternion [x, y, z, w].
extrinsics:
  velodyne:
    xyz: [1.5, 0.0, 1.8]
    rpy: [0.0, 0.0, 0.0]
  camera_optical:                            # optical frame: z forward, x right, y down
    xyz: [1.7, 0.0, 1.5]
    rpy: [-1.5707963, 0.0, -1.5707963]
