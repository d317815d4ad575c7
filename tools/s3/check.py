"""Checks that an S3-compatible server does what the cluster mode's blob store relies on:
multipart uploads (parts of at least 5 MiB, completed in order, the object read back whole and
by range) and conditional writes (PUT with If-None-Match: * creates once, then 412; PUT with
If-Match: <etag> replaces only the version it names).

    python check.py http://127.0.0.1:PORT

Exits 0 when every check holds; prints what failed otherwise.
"""

import hashlib
import os
import sys
import uuid

import boto3
from botocore.config import Config
from botocore.exceptions import ClientError


def status(err: ClientError) -> int:
    return err.response.get("ResponseMetadata", {}).get("HTTPStatusCode", 0)


def main() -> int:
    endpoint = sys.argv[1]
    s3 = boto3.client(
        "s3",
        endpoint_url=endpoint,
        aws_access_key_id="test",
        aws_secret_access_key="test",
        region_name="us-east-1",
        config=Config(s3={"addressing_style": "path"}, retries={"max_attempts": 1}),
    )
    bucket = "check-" + uuid.uuid4().hex[:12]
    s3.create_bucket(Bucket=bucket)
    failures = []

    # Multipart: two parts of 5 MiB and a short last one.
    key = "clouds/" + uuid.uuid4().hex
    parts_data = [os.urandom(5 * 1024 * 1024), os.urandom(5 * 1024 * 1024), os.urandom(1234)]
    up = s3.create_multipart_upload(Bucket=bucket, Key=key)
    parts = []
    for n, data in enumerate(parts_data, start=1):
        r = s3.upload_part(Bucket=bucket, Key=key, UploadId=up["UploadId"], PartNumber=n, Body=data)
        parts.append({"PartNumber": n, "ETag": r["ETag"]})
    s3.complete_multipart_upload(
        Bucket=bucket, Key=key, UploadId=up["UploadId"], MultipartUpload={"Parts": parts}
    )
    whole = b"".join(parts_data)
    got = s3.get_object(Bucket=bucket, Key=key)["Body"].read()
    if hashlib.sha256(got).digest() != hashlib.sha256(whole).digest():
        failures.append("multipart: the object read back differs from its parts")
    lo, hi = 5 * 1024 * 1024 - 10, 5 * 1024 * 1024 + 9
    ranged = s3.get_object(Bucket=bucket, Key=key, Range=f"bytes={lo}-{hi}")
    if ranged["Body"].read() != whole[lo : hi + 1] or ranged["ResponseMetadata"]["HTTPStatusCode"] != 206:
        failures.append("ranged read across a part boundary is wrong")

    # Conditional create.
    key2 = "jobs/" + uuid.uuid4().hex
    first = s3.put_object(Bucket=bucket, Key=key2, Body=b"one", IfNoneMatch="*")
    try:
        s3.put_object(Bucket=bucket, Key=key2, Body=b"two", IfNoneMatch="*")
        failures.append("If-None-Match: * overwrote an existing object")
    except ClientError as e:
        if status(e) != 412:
            failures.append(f"If-None-Match: * on an existing object gave {status(e)}, not 412")
    if s3.get_object(Bucket=bucket, Key=key2)["Body"].read() != b"one":
        failures.append("the conditional create's object changed")

    # Compare-and-swap on the ETag.
    second = s3.put_object(Bucket=bucket, Key=key2, Body=b"three", IfMatch=first["ETag"])
    try:
        s3.put_object(Bucket=bucket, Key=key2, Body=b"four", IfMatch=first["ETag"])
        failures.append("If-Match with a stale ETag replaced the object")
    except ClientError as e:
        if status(e) != 412:
            failures.append(f"If-Match with a stale ETag gave {status(e)}, not 412")
    if s3.get_object(Bucket=bucket, Key=key2)["Body"].read() != b"three":
        failures.append(f"If-Match: the object is not the version {second['ETag']} wrote")

    for f in failures:
        print("FAIL:", f)
    if not failures:
        print("ok: multipart, ranged reads, If-None-Match and If-Match")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
