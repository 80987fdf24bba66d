// Camera calibration files. Reads OpenCV calibration YAML (cv::FileStorage: camera_matrix,
// distortion_coefficients, image_width, image_height), ROS camera_info YAML (plumb_bob) and
// ORB-SLAM/stella_vslam-style settings (Camera.fx ...), plus the text layouts of the shipped
// real data sets (KITTI calib.txt, Hamlyn intrinsic/distortion text, fx fy cx cy lists).
#pragma once

#include <string>

#include "core/geometry/camera.hpp"

namespace qdslam {

// Detects the format from the content (never the extension):
//  * OpenCV calibration (cv::FileStorage YAML or XML): image_width, image_height,
//    camera_matrix and distortion_coefficients as !!opencv-matrix; 4, 5, 8, 12 or 14
//    coefficients, those beyond k3 must be zero;
//  * ROS camera_info YAML: image_width, image_height, camera_matrix {rows, cols, data},
//    distortion_model plumb_bob (or rational_polynomial with k4 = k5 = k6 = 0),
//    distortion_coefficients; rectification/projection_matrix shapes are checked when present;
//  * ORB-SLAM2 (Camera.fx ...), ORB-SLAM3 (Camera1.fx ..., Camera.type PinHole) and stella_vslam
//    (Camera.fx or nested Camera: {fx ...}, model perspective) settings; the size comes from
//    Camera.width/height (or Camera.cols/rows).
// Throws IoError naming the file and the missing/invalid key or value; an unrecognised file's
// error lists the formats tried.
CameraIntrinsics read_calibration(const std::string& path);

// Both writers round-trip every double exactly through read_calibration. They throw InputError
// for intrinsics PinholeCamera rejects and IoError (naming the file) when writing fails.
// OpenCV layout: loadable by cv::FileStorage (and by OpenCV's calibration tools).
void write_opencv_calibration(const std::string& path, const CameraIntrinsics& k);
// Complete camera_info: plumb_bob, rectification = identity, projection = [K | 0].
void write_ros_camera_info(const std::string& path, const CameraIntrinsics& k,
                           const std::string& camera_name = "laparoscope");

// The text readers below throw IoError naming the file for a missing file, a token that is not a
// number, a wrong count, or values PinholeCamera rejects.
// KITTI calib.txt: the first line "P0: ..." (any leading "label:") or 12 bare numbers (3x4
// projection). No distortion.
CameraIntrinsics read_kitti_calibration(const std::string& path, int width, int height);
// Hamlyn: 3x3 intrinsic matrix text + a line of distortion coefficients (k1 k2 p1 p2 [k3]).
CameraIntrinsics read_hamlyn_calibration(const std::string& intrinsic_path, const std::string& distortion_path,
                                         int width, int height);
// Four numbers fx fy cx cy, whitespace separated (the sinus data set's camera_intrinsics_per_view).
CameraIntrinsics read_fxfycxcy(const std::string& path, int width, int height);

}  // namespace qdslam
