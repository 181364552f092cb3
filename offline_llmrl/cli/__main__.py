from offline_llmrl.cli import main

main()
