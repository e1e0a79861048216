"""Controllers: the LateralController interface, CasADi MPC, pure pursuit, Stanley, longitudinal control."""
