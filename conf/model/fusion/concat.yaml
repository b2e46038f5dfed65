# Concatenate modality features (out_dim = sum, derived).
name: concat
slot_dropout: 0.0   # modality dropout while training: each sample's window of a slot zeroed with this probability
