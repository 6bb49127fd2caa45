# Chapter order = lecture order. Each chapter: a prose page in book/ and, as its section, the
# exercise notebook generated from course/source by nbgrader (book/exercises/ is generated).
format: jb-book
root: book/intro
parts:
  - caption: Planning with a known model
    numbered: true
    chapters:
      - file: book/01-mdps
        sections:
          - file: book/exercises/01-mdps
      - file: book/02-policy-evaluation
        sections:
          - file: book/exercises/02-policy-evaluation
      - file: book/03-policy-iteration
        sections:
          - file: book/exercises/03-policy-iteration
  - caption: Learning from experience
    numbered: true
    chapters:
      - file: book/04-td-learning
        sections:
          - file: book/exercises/04-td-learning
      - file: book/05-q-learning-sarsa
        sections:
          - file: book/exercises/05-q-learning-sarsa
      - file: book/06-eligibility-traces
        sections:
          - file: book/exercises/06-eligibility-traces
  - caption: Function approximation and deep RL
    numbered: true
    chapters:
      - file: book/07-function-approximation
        sections:
          - file: book/exercises/07-function-approximation
      - file: book/08-dqn
        sections:
          - file: book/exercises/08-dqn
  - caption: Policy gradients and actor-critic
    numbered: true
    chapters:
      - file: book/09-policy-gradients
        sections:
          - file: book/exercises/09-policy-gradients
      - file: book/10-actor-critic
        sections:
          - file: book/exercises/10-actor-critic
  - caption: Games and search
    numbered: true
    chapters:
      - file: book/11-alphazero
        sections:
          - file: book/exercises/11-alphazero
  - caption: For instructors
    chapters:
      - file: book/instructor-guide
