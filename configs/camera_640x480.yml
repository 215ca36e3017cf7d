%YAML:1.0
---
# A 640x480 camera with a 60° horizontal field of view and mild barrel distortion,
# the synthetic source's camera. OpenCV FileStorage YAML, readable by cv2.FileStorage.
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 554.256, 0., 320., 0., 554.256, 240., 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -0.08, 0.03, 0., 0., 0. ]
