"""The outer loop: the flatness B-spline MPC, its constraint rows and its QP backends."""
