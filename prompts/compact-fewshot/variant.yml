extends: compact
