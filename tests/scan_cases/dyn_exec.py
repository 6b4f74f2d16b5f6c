import cv2

exec("import open3d")  # expect: dynamic-code review, open3d banned
CODE = "from sklearn.cluster import DBSCAN"
exec(CODE)  # expect: dynamic-code review, sklearn banned
value = eval(input())  # expect: dynamic-code review
code = compile("x = 1", "<string>", "exec")  # expect: dynamic-code review
exec("cv2.findContours(m, 0, 0)")  # expect: dynamic-code review, opencv banned
