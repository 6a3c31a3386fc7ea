# pilefit: fit the SGGX-microflake SVBRDF of Velinov & Hullin 2016 to the BTFs of eight brushing
# states. Stages: workflow/rules/*.smk; knobs: config/config.yaml (schema workflow/schemas/).
#   snakemake --workflow-profile workflow/profiles/default          # everything
#   snakemake ... textures | previews | diagnostics | renders | exports   # one output kind
#   snakemake ... --config 'states=[top_left]'                      # one state
#   snakemake ... results/synthetic/region/top_left/x0000y0000w16h16.exr   # a region
from snakemake.utils import min_version

min_version("9.0")

# relative to the working directory; --configfile/--config are merged on top of it
# (add --replace-workflow-config to use a config file alone)
configfile: "config/config.yaml"


include: "workflow/rules/common.smk"
include: "workflow/rules/data.smk"
include: "workflow/rules/register.smk"
include: "workflow/rules/fit.smk"
include: "workflow/rules/merge.smk"
include: "workflow/rules/export.smk"
include: "workflow/rules/diagnostics.smk"
include: "workflow/rules/exports.smk"


report: "workflow/report/workflow.rst"


rule all:
    default_target: True
    input:
        all_targets(),


rule textures:
    input:
        textures_targets(),


rule previews:
    input:
        previews_targets(),


rule diagnostics:
    input:
        diagnostics_targets(),


rule renders:
    input:
        renders_targets(),


rule exports:
    input:
        exports_targets(),
