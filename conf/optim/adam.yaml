# Adam with a cosine schedule over the run (our default; the paper's optimiser and split come with protocol=paper).
name: adam
lr: 1.0e-3
weight_decay: 1.0e-4
scheduler: cosine    # none | cosine | step
step_size: 1000      # epochs, for scheduler=step
gamma: 0.1
