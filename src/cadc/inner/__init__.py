"""The inner loop: disturbance observer, CHADC and baseline control laws, gain synthesis."""
