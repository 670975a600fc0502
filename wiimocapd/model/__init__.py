"""Model building blocks, numpy/scipy and sklearn-style: MDL GMM, PCA, RBF, k-NN, smoothing, io."""

from wiimocapd.model.gmm import MDLGaussianMixture
from wiimocapd.model.neighbors import KNNRegressor
from wiimocapd.model.pca import PCA
from wiimocapd.model.rbf import GaussianRBF
from wiimocapd.model.smoothing import CausalLowPass, OneEuroFilter, ZeroPhaseLowPass

__all__ = [
    "PCA",
    "CausalLowPass",
    "GaussianRBF",
    "KNNRegressor",
    "MDLGaussianMixture",
    "OneEuroFilter",
    "ZeroPhaseLowPass",
]
