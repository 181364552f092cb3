extends: aggressive  # rule.yml (the teacher's thresholds) and question.txt from there
episode: marked
