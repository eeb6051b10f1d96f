"""Real-robot inputs: camera images from LCM or OpenCV ``VideoCapture`` as LeafSystems with an
``rgb_image`` output (``image_sources``), the cameras of a set of camera files ready for the pose
estimator (``cameras.AddHardwareCameras``), and camera calibration (``calibration``: intrinsics
from ChArUco board images, world pose from AprilTags at known places).

``image_sources`` and ``cameras`` need Drake; ``calibration`` needs only OpenCV.
"""
