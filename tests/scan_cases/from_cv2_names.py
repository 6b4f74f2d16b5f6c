from cv2 import cvtColor, COLOR_RGB2HSV, findContours  # expect: opencv banned
from cv2 import *  # expect: opencv review
