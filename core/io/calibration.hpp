// Camera calibration files. Reads OpenCV calibration YAML (cv::FileStorage: camera_matrix,
// distortion_coefficients, image_width, image_height), ROS camera_info YAML (plumb_bob) and
// ORB-SLAM/stella_vslam-style settings (Camera.fx ...), plus the text layouts of the shipped
// real data sets (KITTI calib.txt, Hamlyn intrinsic/distortion text, fx fy cx cy lists).
#pragma once

#include <string>

#include "core/geometry/camera.hpp"

namespace qdslam {

// Detects the format from the content. Throws IoError naming the file and the missing/invalid key.
CameraIntrinsics read_calibration(const std::string& path);

void write_opencv_calibration(const std::string& path, const CameraIntrinsics& k);
void write_ros_camera_info(const std::string& path, const CameraIntrinsics& k,
                           const std::string& camera_name = "laparoscope");

// KITTI calib.txt: the first line "P0: ..." or 12 bare numbers (3x4 projection). No distortion.
CameraIntrinsics read_kitti_calibration(const std::string& path, int width, int height);
// Hamlyn: 3x3 intrinsic matrix text + a line of distortion coefficients (k1 k2 p1 p2 [k3]).
CameraIntrinsics read_hamlyn_calibration(const std::string& intrinsic_path, const std::string& distortion_path,
                                         int width, int height);
// Four numbers fx fy cx cy, whitespace separated (the sinus data set's camera_intrinsics_per_view).
CameraIntrinsics read_fxfycxcy(const std::string& path, int width, int height);

}  // namespace qdslam
