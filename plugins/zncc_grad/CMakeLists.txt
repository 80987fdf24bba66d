# "zncc_grad": ZNCC of intensities blended with the normalised correlation of gradient vectors.
qdslam_plugin(zncc_grad SOURCES zncc_grad.cpp LIBS opencv_core opencv_imgproc)
