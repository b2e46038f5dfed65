# @package _global_
# Our default protocol: blocked split (data), early stopping and best-checkpoint on val MAE
# (callbacks), Adam + cosine schedule over a run length that suits small data (optim, trainer).
{}
