"""tvsl_control: time-varying switching-line and discrete sliding-mode control of robot arms."""
