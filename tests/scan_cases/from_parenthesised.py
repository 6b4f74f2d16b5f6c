import numpy as np
from sklearn.cluster import (
    DBSCAN,  # expect: sklearn banned
    KMeans as KM,  # expect: sklearn banned
)
