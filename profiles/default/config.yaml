# Snakemake's default workflow profile: it reads profiles/default/ next to the Snakefile on
# every plain `snakemake` run (another one replaces it: --workflow-profile
# workflow/profiles/slurm repeats the setting). It stays here, not in workflow/profiles/:
# Snakemake looks there only for a workflow/Snakefile. The params profiles are in params/.
#
# A job that was killed is rerun: every allogrid command writes its outputs atomically
# (allogrid.atomic), so an output that exists is complete, and rerunning the job whose end
# Snakemake did not see is always correct (a killed training resumes from its checkpoint).
rerun-incomplete: true
