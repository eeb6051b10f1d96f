# Camera file for `rearrange estimate IMAGE --camera under_table.yaml` (rearrange_drake.robot.perception.camera_model).
# The simulated default `under_table` camera: 640 x 480, 40 deg vertical field of view, below the table top (z = 0), looking straight up: it reads the blocks' bottom tags.
# Intrinsics are in OpenCV's convention (integer pixel = pixel centre) and describe the images that
# Drake's VTK renderer makes for this camera (principal point 0.5 px up-left of CameraConfig's).
# For a real camera, replace them with its calibration (and add `distortion: [k1, k2, p1, p2, k3]`).
# pose = X_WC: the camera frame (x right, y down, z forward) in the world frame (origin at the
# centre of the table top, z up), metres; rotation as Drake RollPitchYaw in degrees.
name: under_table
width: 640
height: 480
intrinsics: {fx: 659.3945806691094, fy: 659.3945806691094, cx: 319.0, cy: 239.0}
pose:
  translation_m: [0.0, 0.0, -0.481]
  rotation_rpy_deg: [0.0, 0.0, 0.0]
