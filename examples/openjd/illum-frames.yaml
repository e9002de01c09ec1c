# An Open Job Description job (the job format of AWS Deadline Cloud) that shades a frame
# range with `illum batch`, a chunk of frames per task so that each task opens the
# device and compiles its pipelines once.
#
#   openjd check examples/openjd/illum-frames.yaml
#   openjd run examples/openjd/illum-frames.yaml -p Scene=/shot/scene.json \
#       -p Input='/shot/gbuffer/f.####.exr' -p Output='/shot/lit/f.####.exr' -p Frames=1001-1100
#
# The task passes its chunk (a range expression such as `1001-1010`) to `--frames`.
# `--progress openjd` prints `openjd_progress:` and `openjd_status:` lines, which Deadline
# Cloud shows as the task's progress and status. `--skip-existing` makes a re-queued task
# finish only what its last attempt did not. Exit codes: README, "Running on a farm".
specificationVersion: jobtemplate-2023-09
extensions:
  - TASK_CHUNKING
name: illum {{Param.Frames}}
parameterDefinitions:
  - name: Illum
    type: STRING
    description: The illum executable (a path, or a name on PATH).
    default: illum
  - name: Scene
    type: PATH
    objectType: FILE
    dataFlow: IN
    description: The scene (JSON).
  - name: Input
    type: STRING
    description: The G-buffer sequence, e.g. /shot/gbuffer/f.####.exr.
  - name: Output
    type: STRING
    description: The output sequence, e.g. /shot/lit/f.####.exr.
  - name: Frames
    type: STRING
    description: The frames, e.g. 1001-1100 or 1-10:2.
    default: "1-10"
  - name: FramesPerTask
    type: INT
    description: Frames each task shades.
    default: 10
    minValue: 1
  - name: Device
    type: STRING
    description: The Vulkan device (auto follows the GPU the worker was assigned).
    default: auto
steps:
  - name: Shade
    parameterSpace:
      taskParameterDefinitions:
        - name: Frame
          type: CHUNK[INT]
          range: "{{Param.Frames}}"
          chunks:
            defaultTaskCount: "{{Param.FramesPerTask}}"
            rangeConstraint: NONCONTIGUOUS
    script:
      actions:
        onRun:
          command: "{{Param.Illum}}"
          args:
            - batch
            - --scene
            - "{{Param.Scene}}"
            - --input
            - "{{Param.Input}}"
            - --output
            - "{{Param.Output}}"
            - --frames
            - "{{Task.Param.Frame}}"
            - --device
            - "{{Param.Device}}"
            - --skip-existing
            - --progress
            - openjd
