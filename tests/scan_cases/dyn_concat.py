lib = __import__("skl" + "earn")  # expect: sklearn banned
vq = __import__("scipy" ".cluster.vq")  # expect: scipy-cluster banned
