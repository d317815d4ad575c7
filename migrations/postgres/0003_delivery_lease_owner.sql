-- As migrations/sqlite/0008_delivery_lease_owner.sql: the node whose attempt holds a webhook
-- delivery, so that a node starting again ends its own leases only.
ALTER TABLE webhook_deliveries ADD COLUMN lease_owner TEXT;
