"""A quick guard that the main job's composition learns forces on held-out blocks (default suite)."""

from __future__ import annotations


def test_contact_tcn_beats_the_median_by_far_on_held_out_blocks(compose):
    from forcevision.cli.train import run

    cfg = compose(
        [
            "experiment=contact_tcn_liver",
            "data.synthetic.n_recordings=2",
            "data.synthetic.frames=300",
            "data.synthetic.rgb_size=32",
            "data.synthetic.depth_size=96",
            "trainer.max_epochs=12",
            "trainer.accelerator=cpu",
            "logger=none",
            "+trainer.enable_progress_bar=false",
        ]
    )
    metrics = run(cfg)
    model, median = metrics["test"]["mae"], metrics["baselines"]["median"]["test"]["mae"]
    print(f"contact_tcn (2 x 300 frames, 12 epochs): test MAE {model:.3f} N vs median {median:.3f} N")
    assert model < 0.6 * median
    assert metrics["rest_depth"] and set(metrics["rest_depth"].values()) == {"train"}
