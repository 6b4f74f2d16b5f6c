import cv2 as cv


def blobs(mask, pts, img):
    contours, _ = cv.findContours(mask, cv.RETR_EXTERNAL, cv.CHAIN_APPROX_SIMPLE)  # expect: opencv banned
    _, labels, centres = cv.kmeans(pts, 3, None, None, 10, 0)  # expect: opencv banned
    ellipse = cv.fitEllipse(contours[0])  # expect: opencv banned
    ok, rvec, tvec, inl = cv.solvePnPRansac(pts, pts, None, None)  # expect: opencv banned
    hsv = cv.cvtColor(img, cv.COLOR_BGR2HSV)
    return hsv, ellipse
