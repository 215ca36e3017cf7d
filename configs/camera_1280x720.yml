%YAML:1.0
---
# A 1280x720 camera (720p, as the seed's LifeCam HD) with a 60° horizontal field of view and
# mild barrel distortion. OpenCV FileStorage YAML, readable by cv2.FileStorage.
image_width: 1280
image_height: 720
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1108.512, 0., 640., 0., 1108.512, 360., 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -0.08, 0.03, 0., 0., 0. ]
