import sklearn.cluster  # expect: sklearn banned

labels = sklearn.cluster.DBSCAN(eps=0.1).fit_predict([[0, 0]])  # expect: sklearn banned
