"""Real-robot inputs and the closed loop on hardware: camera images from LCM or OpenCV
``VideoCapture`` as LeafSystems with an ``rgb_image`` output (``image_sources``), the cameras of a
set of camera files ready for the pose estimator (``cameras``), camera calibration
(``calibration``: intrinsics from ChArUco board images, world pose from AprilTags at known
places), the scenario's ``hardware`` section (``config``), the limit checks and holds between the
controller and the arm (``command_guard``), the LCM command publisher (``iiwa_lcm``), running the
diagram on the arm and the dry run (``runner``), and the simulated station as a stand-in robot on
LCM (``hardware_sim``).

``calibration`` and ``config`` need only OpenCV / the standard library; the others need Drake.
"""
