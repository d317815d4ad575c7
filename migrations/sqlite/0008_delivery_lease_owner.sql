-- Which node's attempt holds a webhook delivery (issue 11): a node that starts again ends
-- its own leases only, never those of another node's attempts in flight. NULL while no
-- attempt holds the row.
ALTER TABLE webhook_deliveries ADD COLUMN lease_owner TEXT;
