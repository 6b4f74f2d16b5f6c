# Every allowed form: no finding at all.
import math
import struct
from collections import deque

import cv2
import numpy as np
import rclpy
from rclpy.node import Node
from scipy.spatial import cKDTree, KDTree
from scipy.spatial.transform import Rotation as R
import scipy.spatial.transform
from sensor_msgs.msg import PointCloud2, PointField
import sensor_msgs_py.point_cloud2 as pc2


def colours(img, lo, hi):
    hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV)
    mask = cv2.inRange(hsv, lo, hi)
    both = cv2.bitwise_and(img, img, mask=mask)
    inv = cv2.bitwise_not(mask)
    h, s, v = cv2.split(hsv)
    merged = cv2.merge([h, s, v])
    _, th = cv2.threshold(v, 127, 255, cv2.THRESH_BINARY)
    return both, inv, merged, th, cv2.__version__


def neighbours(pts):
    tree = cKDTree(pts)
    rot = R.from_euler("x", 90, degrees=True)
    other = scipy.spatial.transform.Rotation.identity()
    # import open3d  -- a comment is not an import
    text = "import sklearn"  # nor is a string that is never run
    return tree.query(pts, k=5), rot, other, text, KDTree(pts)
