"""The IPOPT options a config may pass on (``ocp.ipopt.options``): a whitelist.

Options that name, read or write files or load libraries are not in it (output_file,
file_print_level, file_append, option_file_name, hsllib, pardisolib, the out-of-core
MA77's ma77_*), nor those that print IPOPT's option lists (print_options_documentation,
print_user_options, print_options_mode): a config must not be able to truncate a file
or run a library's code, and hocp writes only its results and cache folders. An option
not listed (IPOPT 3.14's, without those four that have their own keys: max_iter, tol,
print_level, mu_strategy) is refused too, so that one added by a later IPOPT is only
passed on once it is known to be harmless.
"""
from __future__ import annotations

IPOPT_OPTIONS = frozenset("""
    accept_every_trial_step acceptable_compl_inf_tol acceptable_constr_viol_tol
    acceptable_dual_inf_tol acceptable_iter acceptable_obj_change_tol acceptable_tol
    adaptive_mu_globalization alpha_for_y alpha_for_y_tol barrier_tol_factor bound_frac
    bound_mult_init_method bound_mult_init_val bound_mult_reset_threshold bound_push
    bound_relax_factor check_derivatives_for_naninf compl_inf_tol constr_mult_init_max
    constr_mult_reset_threshold constr_viol_tol derivative_test
    derivative_test_first_index derivative_test_perturbation derivative_test_print_all
    derivative_test_tol diverging_iterates_tol dual_inf_tol expect_infeasible_problem
    expect_infeasible_problem_ctol expect_infeasible_problem_ytol fast_step_computation
    first_hessian_perturbation fixed_mu_oracle fixed_variable_treatment grad_f_constant
    hessian_approximation hessian_constant honor_original_bounds inf_pr_output
    jac_c_constant jac_d_constant jacobian_regularization_value least_square_init_duals
    least_square_init_primal limited_memory_init_val limited_memory_init_val_max
    limited_memory_init_val_min limited_memory_initialization limited_memory_max_history
    limited_memory_max_skipping limited_memory_update_type linear_scaling_on_demand
    linear_solver linear_system_scaling ma27_la_init_factor ma27_liw_init_factor
    ma27_meminc_factor ma27_pivtol ma27_pivtolmax ma27_print_level
    ma57_automatic_scaling ma57_block_size ma57_node_amalgamation ma57_pivot_order
    ma57_pivtol ma57_pivtolmax ma57_pre_alloc ma57_print_level ma57_small_pivot_flag
    ma86_nemin ma86_order ma86_print_level ma86_scaling ma86_small ma86_static ma86_u
    ma86_umax ma97_nemin ma97_order ma97_print_level ma97_scaling ma97_small ma97_u
    ma97_umax max_cpu_time max_hessian_perturbation max_refinement_steps max_soc
    max_wall_time mehrotra_algorithm min_hessian_perturbation min_refinement_steps
    mu_init mu_linear_decrease_factor mu_max mu_max_fact mu_min mu_oracle
    mu_superlinear_decrease_power mu_target mumps_mem_percent mumps_permuting_scaling
    mumps_pivot_order mumps_pivtol mumps_pivtolmax mumps_print_level mumps_scaling
    neg_curv_test_reg neg_curv_test_tol nlp_lower_bound_inf nlp_scaling_max_gradient
    nlp_scaling_method nlp_scaling_min_value nlp_upper_bound_inf obj_scaling_factor
    pardiso_matching_strategy pardiso_max_iterative_refinement_steps pardiso_msglvl
    pardiso_order perturb_dec_fact perturb_inc_fact perturb_inc_fact_first
    point_perturbation_radius print_frequency_iter print_frequency_time
    print_info_string print_timing_statistics quality_function_max_section_steps
    recalc_y recalc_y_feas_tol required_infeasibility_reduction slack_bound_frac
    slack_bound_push soc_method soft_resto_pderror_reduction_factor spral_cpu_block_size
    spral_gpu_perf_coeff spral_ignore_numa spral_max_load_inbalance spral_min_gpu_work
    spral_nemin spral_order spral_pivot_method spral_print_level spral_scaling
    spral_small spral_small_subtree_threshold spral_u spral_umax spral_use_gpu
    start_with_resto timing_statistics warm_start_bound_frac warm_start_bound_push
    warm_start_init_point warm_start_mult_bound_push warm_start_mult_init_max
    warm_start_slack_bound_frac warm_start_slack_bound_push
    watchdog_shortened_iter_trigger watchdog_trial_iter_max
""".split())

# linear solvers that write files: MA77 keeps its factors out of core, in files
FILE_WRITING_SOLVERS = frozenset({"ma77"})

_ALLOWED = "allowed: IPOPT's numerical options, listed in hysteresis_ocp/config/ipopt_options.py"


def refused_ipopt_option(key: str, value) -> str | None:
    """None for an option a config may pass to IPOPT; otherwise one line naming ``key``
    and saying why, with what is allowed."""
    name = key if len(key) <= 40 else key[:37] + "..."
    if key not in IPOPT_OPTIONS:
        touches = any(w in key for w in ("file", "lib", "print_user", "print_options"))
        why = ("names, reads or writes a file or a library" if touches
               else "not an IPOPT option hocp passes on")
        return f"{name}: {why} ({_ALLOWED})"
    if key == "linear_solver" and str(value).lower() in FILE_WRITING_SOLVERS:
        return f"{name}: ma77 writes its factors to files (allowed: the other linear solvers)"
    return None
