"""The built-in campaign files, and the built-in campaign sets ``cadc tune`` trains and
validates on (docs/guide/fairness.md): each set a list of these campaigns, one manoeuvre each."""

#: name -> campaigns, in the order a trial's rounds fly them
SETS: dict[str, tuple[str, ...]] = {
    "training": (
        "train-hover",
        "train-step",
        "train-square",
        "train-circle",
        "train-figure8",
        "train-turn",
    ),
    "validation": (
        "validation-hop",
        "validation-climb",
        "validation-slalom",
        "validation-diagonal",
    ),
}
