"""Roll, pitch and yaw of a unit quaternion [w, x, y, z] by the closed-form Z-Y-X angles
(R = Rz(yaw) Ry(pitch) Rx(roll)), after normalising it: the peers' own road from a
quaternion to the angles posewatch writes, sharing no code with it."""
import math


def rpy(w, x, y, z):
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw
