# Render a camera path as a Kubernetes Indexed Job into a shared volume, then assemble the video.
# Each pod renders every 8th frame: `--shard auto` reads JOB_COMPLETION_INDEX, and the count
# comes from NERFPP_SHARD_COUNT, which must equal `completions`. A retried pod skips the frames
# already written (frames are written atomically). After the Job completes:
#   kubectl create job nerfpp-video --image=IMAGE -- nerfpp video /data/frames --out /data/path.mp4
apiVersion: batch/v1
kind: Job
metadata:
  name: nerfpp-render
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 8
  backoffLimitPerIndex: 3
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: render
          image: registry.example.com/nerfpp:latest   # an image with nerfpp and a Vulkan driver
          command:
            - nerfpp
            - render
            - --model=/data/model.safetensors
            - --path=/data/scene/camera_path
            - --out=/data/frames
            - --shard=auto
          env:
            - name: NERFPP_SHARD_COUNT
              value: "8"
          resources:
            limits:
              nvidia.com/gpu: 1
          volumeMounts:
            - name: data
              mountPath: /data
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: nerfpp-data
