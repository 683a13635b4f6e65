# evovis workers on Kubernetes: a Deployment of stateless worker pods that read the database
# and store URLs (and the S3 credentials) from a Secret. Scale with
#   kubectl scale deployment/evovis-worker --replicas=16
#
#   kubectl create secret generic evovis \
#     --from-literal=EVOVIS_DB='postgres://evovis:SECRET@postgres:5432/evovis' \
#     --from-literal=EVOVIS_STORE='s3://evovis-artifacts/lab' \
#     --from-literal=AWS_ACCESS_KEY_ID=... --from-literal=AWS_SECRET_ACCESS_KEY=... \
#     --from-literal=AWS_REGION=eu-west-1
#   kubectl apply -f workers.yaml
#
# The image holds the evovis binary and the MuJoCo venv (EVOVIS_VENV); a pod's only disk is
# an emptyDir for scratch. A rollout or scale-down sends SIGTERM: the worker hands its job back
# within --stop-within (20 s), inside terminationGracePeriodSeconds.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: evovis-worker
  labels: {app: evovis-worker}
spec:
  replicas: 4
  selector:
    matchLabels: {app: evovis-worker}
  template:
    metadata:
      labels: {app: evovis-worker}
    spec:
      terminationGracePeriodSeconds: 40
      containers:
        - name: worker
          image: registry.example.org/evovis:latest
          args: ["worker", "--lease-secs", "30", "--stop-within", "20"]
          envFrom:
            - secretRef: {name: evovis}
          env:
            - name: EVOVIS_VENV
              value: /opt/evovis/.venv
            - name: HOSTNAME
              valueFrom: {fieldRef: {fieldPath: metadata.name}}
          workingDir: /scratch
          volumeMounts:
            - {name: scratch, mountPath: /scratch}
          resources:
            requests: {cpu: "1", memory: 2Gi}
            limits: {memory: 4Gi}
      volumes:
        - name: scratch
          emptyDir: {}
