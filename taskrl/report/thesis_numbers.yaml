# Numbers the theses report, for `taskrl report --html` to show beside ours.
#
# Every entry cites where its numbers stand: the thesis (001 = A. C. Li, "Algorithms for
# Multi-task Reinforcement Learning", UC Berkeley 2020; 003 = "Learning to be Taught", see
# ../shared/papers/), the figure or table, and the page. Pages are those the thesis's own
# "List of Figures" / "List of Tables" (and table of contents, for sections) give; the text
# copies in ../shared/papers/ carry no page breaks, so a passage is cited by its section too.
#
# Only numbers that appear in the thesis text are written here. Figures whose values the text
# does not state (Fig 3.4, Fig 2.3, Fig 5.1) have no numbers: only the seed count and the claims
# the text makes about them, quoted. Values described as "about 70%" are kept with
# `approx: true`; bounds ("not ... more than half") as `at_most`.
#
# `presets`: the taskrl presets that reproduce the row (a `-quick` variant of a preset matches
# the same row; the report says that its budget is not the thesis's).

thesis_001_table_2_1:
  cite: "thesis 001, Table 2.1 (p. 15), §2.6 'Robustness to Dynamics Perturbations'"
  caption: >-
    Zero-shot transfer performance. The final return in the initial environment is shown, as
    well as the average return over 25 rollouts in each new modified environment.
  columns: [initial, mass, damping, inertia, friction]  # the thesis's "Dampening" = damping
  rows:
    - {env: SnakeGather, algorithm: Flat PPO, presets: [ppo-snakegather],
       initial: 2.72, mass: 3.16, damping: 2.75, inertia: 2.11, friction: 2.75,
       change_pct: {mass: 16, damping: 1, inertia: -22, friction: 1}}
    - {env: SnakeGather, algorithm: "HiPPO, p = 10", presets: [hippo-p10-snakegather],
       initial: 4.38, mass: 3.28, damping: 3.27, inertia: 3.03, friction: 3.27,
       change_pct: {mass: -25, damping: -25, inertia: -31, friction: -25}}
    - {env: SnakeGather, algorithm: "HiPPO random p", presets: [hippo-snakegather],
       initial: 5.11, mass: 4.09, damping: 4.03, inertia: 3.21, friction: 4.03,
       change_pct: {mass: -20, damping: -21, inertia: -37, friction: -21}}
    - {env: AntGather, algorithm: Flat PPO, presets: [ppo-antgather],
       initial: 2.25, mass: 2.53, damping: 2.13, inertia: 2.36, friction: 1.96,
       change_pct: {mass: 12, damping: -5, inertia: 5, friction: -13}}
    - {env: AntGather, algorithm: "HiPPO, p = 10", presets: [hippo-p10-antgather],
       initial: 3.84, mass: 3.31, damping: 3.37, inertia: 2.88, friction: 3.07,
       change_pct: {mass: -14, damping: -12, inertia: -25, friction: -20}}
    - {env: AntGather, algorithm: "HiPPO random p", presets: [hippo-antgather],
       initial: 3.22, mass: 3.37, damping: 2.57, inertia: 3.36, friction: 2.84,
       change_pct: {mass: 5, damping: -20, inertia: 4, friction: -12}}

thesis_001_table_2_2:
  cite: "thesis 001, Table 2.2 (p. 16), §2.6 'Skill Diversity Assumption'"
  caption: >-
    Empirical evaluation of Lemma 1: cosine similarity between the approximate and the exact
    gradient (Eq. 2.3), the largest probability of the action under other skills (epsilon) and
    under the actual latent; mean and standard deviation over the full batch collected at
    iteration 10.
  # skills: "given" = HiPPO fine-tuning pretrained skills (a run with skills_from), "random" =
  # HiPPO from randomly initialised skills (learning from scratch).
  rows:
    - {env: SnakeGather, algorithm: HiPPO on given skills, skills: given, presets: [],
       cos: [0.98, 0.01], eps: [0.09, 0.04], pi_z: [0.44, 0.03]}
    - {env: SnakeGather, algorithm: HiPPO on random skills, skills: random,
       presets: [hippo-snakegather],
       cos: [0.97, 0.03], eps: [0.12, 0.03], pi_z: [0.32, 0.04]}
    - {env: AntGather, algorithm: HiPPO on given skills, skills: given, presets: [],
       cos: [0.96, 0.04], eps: [0.11, 0.05], pi_z: [0.40, 0.08]}
    - {env: AntGather, algorithm: HiPPO on random skills, skills: random,
       presets: [hippo-antgather],
       cos: [0.94, 0.03], eps: [0.13, 0.05], pi_z: [0.31, 0.09]}

thesis_001_fig_3_4:
  cite: "thesis 001, Figure 3.4 (p. 27), §3.5 'Does Relabeling Help?'"
  seeds: 10  # caption: "10 seeds were used for all runs."
  numbers: none  # learning curves only; the text states no final returns
  # the thesis's strategy names, in the order §3.5 introduces them, by taskrl relabeler
  strategies:
    none: "None (no relabeling)"
    random: "IU (Intentional-Unintentional, random z')"
    her: "HER"
    max_reward: "Reward relabeling"
    advantage: "Advantage Relabeling"
    air: "AIR (approximate IRL)"
  # Panels: (a) and (b) are named in the preset docstrings and the caption ("In (a), AIR
  # learning curve obscures the Advantage learning curve"); (c)-(e) follow the environment
  # order of Fig 3.3 and §3.5 (PointTrajectory, PointReacher, Fetch, HalfCheetah,
  # AntDirection), which the caption's "(d) and (e), where we use N = 500 for AIR" fits.
  panels:
    PointTrajectory: "(a)"
    PointReacher: "(b)"
    Fetch: "(c)"
    HalfCheetahMultiObjective: "(d)"
    AntDirection: "(e)"
  claims:
    - "On all tasks, AIR and Advantage Relabeling outperform the baselines in both
      sample-efficiency and asymptotic performance."
    - "Both of our relabeling strategies outperform the Intentional-Unintentional Agent."
    - "AIR achieves higher asymptotic performance than HER on both these environments
      [PointReacher and Fetch]."
    - "(caption) In (a), AIR learning curve obscures the Advantage learning curve."

thesis_001_fig_2_3:
  cite: "thesis 001, Figure 2.3 (p. 13), §2.6 'Learning from Scratch and Time-Commitment'"
  numbers: none  # learning curves only
  claims:
    - "training from scratch with HiPPO leads to faster learning and better performance than
      flat PPO"
    - "PPO with action repeat converges at a lower performance than our method"
    - "the poor performance of the ablation where we set p = 1"

thesis_003_fig_5_1:
  cite: "thesis 003, Figure 5.1 (p. 20), §5.1"
  seeds: 3  # caption: "Every configuration was trained with three random seeds"
  numbers: none
  claims:
    - "a higher replay ratio results in a better sample efficiency. But there are no
      significant efficiency gains for replay ratios higher than four."

thesis_003_fig_5_3:
  cite: "thesis 003, Figure 5.3 (p. 22), §5.2.1 'ML10 Benchmark'"
  seeds: 3  # caption: "one standard deviation over three training runs"
  metric: average trial success (fraction of trials solved), at the end of training
  rows:
    - {label: ML10 rewards only, presets: [ml10-rewards],
       train_success: {value: 0.70, approx: true}, test_success: {value: 0.30, approx: true},
       quote: "The agent that observes only rewards is able to solve only about 70% of the
         training trials and about 30% of the test trials."}
    - {label: ML10 demonstrations, presets: [ml10-demo],
       quote: "able to solve almost all training tasks in all three trials ... On the test
         tasks, the agents solve only just over half of the trials with demonstrations"}
    - {label: ML10 language, presets: [ml10-language],
       quote: "able to solve almost all training tasks in all three trials ... and even less
         [than just over half of the test trials] with language instructions"}

thesis_003_fig_5_5:
  cite: "thesis 003, Figure 5.5 (p. 24), §5.2.2 'ML10 Ablation'"
  metric: average trial success
  rows:
    - {label: ML10 demonstrations without PopArt, presets: [ml10-demo-no-popart],
       train_success: {at_most: 0.5},
       quote: "Without this the agent does not learn to solve more than half of the training
         tasks."}

thesis_003_fig_5_6:
  cite: "thesis 003, Figure 5.6 (p. 25), §5.2.3 'ML45 Benchmark'"
  seeds: 1  # "we were only able to test both configurations with one random seed"
  metric: average trial success
  rows:
    - {label: ML45 demonstrations, presets: [ml45-demo], test_success: {value: 0.40, approx: true},
       quote: "both versions are able to learn almost all training tasks and about 40% of the
         test tasks."}
    - {label: ML45 language, presets: [ml45-language],
       test_success: {value: 0.40, approx: true},
       quote: "both versions are able to learn almost all training tasks and about 40% of the
         test tasks."}
