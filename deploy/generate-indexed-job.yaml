# A training set as a Kubernetes Indexed Job: pod k makes shard k of `completions` (lychee-sim reads
# JOB_COMPLETION_INDEX; Kubernetes does not export the completion count, so LYCHEE_SIM_SHARD_COUNT must equal
# `completions`). All pods write into one ReadWriteMany volume; a retried pod skips its finished scenes.
# When the Job has completed, merge once:
#
#   kubectl apply -f deploy/generate-indexed-job.yaml
#   kubectl wait --for=condition=complete job/lychee-generate --timeout=24h
#   kubectl run lychee-merge --rm -i --restart=Never --image=lychee-sim:latest \
#     --overrides='{"spec":{"volumes":[{"name":"sets","persistentVolumeClaim":{"claimName":"lychee-sets"}}],
#       "containers":[{"name":"m","image":"lychee-sim:latest","args":["merge","--out","/sets/lychee-10k"],
#       "volumeMounts":[{"name":"sets","mountPath":"/sets"}]}]}}'
# Checked against the Kubernetes API schema of 1.33 and 1.37 (kubernetes-validate --strict): tests/deploy_manifests.rs.
apiVersion: batch/v1
kind: Job
metadata:
  name: lychee-generate
spec:
  completionMode: Indexed
  completions: 16
  parallelism: 16
  backoffLimitPerIndex: 3
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: generate
          image: lychee-sim:latest   # any image with the lychee-sim binary on PATH
          args: ["generate", "--count", "10000", "--seed", "2023", "--out", "/sets/lychee-10k", "--no-progress"]
          env:
            - name: LYCHEE_SIM_SHARD_COUNT
              value: "16"            # = completions
            - name: RAYON_NUM_THREADS
              value: "8"             # = the CPU request
          resources:
            requests: {cpu: "8", memory: 8Gi}
            limits: {memory: 8Gi}
          volumeMounts:
            - {name: sets, mountPath: /sets}
      volumes:
        - name: sets
          persistentVolumeClaim:
            claimName: lychee-sets   # ReadWriteMany
